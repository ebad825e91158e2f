"""A detector's output for a video, as the pseudo-rewards read it.

Detections come from a file in the format detectors write (COCO results: detectron2's,
mmdetection's and ultralytics' ``save_json``), or from a function run in-process on the frames
(``--detector module:function``). Either way each detection is a category of the detector's
label set, a score in [0, 1], a box [x, y, width, height] in the source frame's pixels and,
optionally, a mask (COCO RLE or polygons, decoded with pycocotools).

**Which frame.** A detection's ``image_id`` is the frame's index in the video's decode order
(0-based), unless the file (or ``--images``) lists the images: then each image's ``file_name``
ends in its frame number, as ``ffmpeg -i tour.mp4 frames/%06d.png`` numbers them (from 1;
``first_frame_number``).

**Which class.** The label set maps category ids to names (COCO 2017's 80 classes by default, or
the file's own ``categories``); the class map maps names to the five target classes (COCO's
"bed", "chair", "couch", "dining table", "toilet" by default). Categories of the label set
outside the class map (a person, a tv) are ignored; a category id outside the label set is an
error, as is an image id that is not a frame of the video.

**The reward rule** (RewardRule, in sim_runner.learning.labels.rewards): a frame rewards class
c when the class's detections scoring at least ``min_score[c]`` together cover more than
``min_area[c]`` of the robot's view; frame_arrays measures that area.
"""

from __future__ import annotations

import importlib
import json
import math
import re
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from client.vocabulary import CATEGORIES
from sim_runner.learning.labels.rewards import RewardRule

#: COCO 2017's 80 detection categories, by their ids in the annotation files (1-90, with gaps).
_COCO_NAMES = (
    "person|bicycle|car|motorcycle|airplane|bus|train|truck|boat|traffic light|fire hydrant|"
    "|stop sign|parking meter|bench|bird|cat|dog|horse|sheep|cow|elephant|bear|zebra|giraffe|"
    "|backpack|umbrella|||handbag|tie|suitcase|frisbee|skis|snowboard|sports ball|kite|"
    "baseball bat|baseball glove|skateboard|surfboard|tennis racket|bottle||wine glass|cup|"
    "fork|knife|spoon|bowl|banana|apple|sandwich|orange|broccoli|carrot|hot dog|pizza|donut|"
    "cake|chair|couch|potted plant|bed||dining table|||toilet||tv|laptop|mouse|remote|"
    "keyboard|cell phone|microwave|oven|toaster|sink|refrigerator||book|clock|vase|scissors|"
    "teddy bear|hair drier|toothbrush"
)
COCO_CATEGORIES: dict[int, str] = {
    k: name for k, name in enumerate(_COCO_NAMES.split("|"), start=1) if name
}
#: The detector's names of the five classes (COCO's by default).
DEFAULT_CLASS_MAP: dict[str, str] = {
    "bed": "bed",
    "chair": "chair",
    "couch": "couch",
    "dining table": "dining_table",
    "toilet": "toilet",
}


class DetectionsError(ValueError):
    """Detections that cannot be used; the message names their file (or the detector)."""


def parse_per_class(text: str, default: Mapping[str, float], what: str) -> dict[str, float]:
    """``0.5`` (every class) or ``bed=0.6,chair=0.4`` (those classes; the rest default)."""
    out = dict(default)
    text = text.strip()
    try:
        if "=" not in text:
            return dict.fromkeys(CATEGORIES, float(text))
        for part in text.split(","):
            name, _, value = part.partition("=")
            name = name.strip()
            if name not in CATEGORIES:
                raise ValueError(f"unknown class {name!r} (classes: {', '.join(CATEGORIES)})")
            out[name] = float(value)
    except ValueError as exc:
        raise ValueError(f"{what}: {exc}") from exc
    return out


@dataclass(frozen=True)
class VideoDetection:
    """One detection of a target class in a video frame, as a detector's output gives it: score,
    box [x, y, w, h] in source pixels, and the COCO segmentation (RLE or polygons) when the
    detector gave one. (Not a robot's client.detections.Detection, which carries a distance.)"""

    category: str
    score: float
    bbox: tuple[float, float, float, float]
    segmentation: Any = None


#: Frame index -> that frame's detections of the target classes.
FrameDetections = dict[int, list[VideoDetection]]


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise DetectionsError(f"{path}: cannot be read ({exc})") from exc
    except json.JSONDecodeError as exc:
        raise DetectionsError(f"{path}: not valid JSON ({exc})") from exc


def _frame_of(file_name: str, first_frame_number: int) -> int | None:
    digits = re.findall(r"\d+", Path(file_name).stem)
    return int(digits[-1]) - first_frame_number if digits else None


def load_coco(
    path: str | Path,
    labels: Mapping[int, str] | None = None,
    class_map: Mapping[str, str] | None = None,
    images: str | Path | None = None,
    first_frame_number: int = 1,
) -> FrameDetections:
    """The target-class detections of a COCO results file (a list of detections, or a dict
    with "annotations" and optionally "images" and "categories"), by frame index.

    labels: category id -> name (default the file's "categories", else COCO 2017's);
    class_map: name -> target class (default DEFAULT_CLASS_MAP); images: a COCO file whose
    "images" map image ids to file names ending in frame numbers (default the file's own).
    DetectionsError for a malformed file, an unknown category id or image id.
    """
    path = Path(path)
    found = _read_json(path)
    listed_images: Any = None
    if isinstance(found, dict):
        if labels is None and "categories" in found:
            labels = labels_from(found["categories"], path)
        listed_images = found.get("images")
        found = found.get("annotations")
    if not isinstance(found, list):
        raise DetectionsError(
            f"{path}: not COCO detections (a list of results, or a dict with 'annotations')"
        )
    if images is not None:
        images_file = Path(images)
        listed = _read_json(images_file)
        listed_images = listed.get("images") if isinstance(listed, dict) else listed
        if not isinstance(listed_images, list):
            raise DetectionsError(f"{images_file}: has no 'images' list")
    frame_of = _image_frames(listed_images, path, first_frame_number)
    labels = COCO_CATEGORIES if labels is None else labels
    class_map = DEFAULT_CLASS_MAP if class_map is None else class_map
    out: FrameDetections = {}
    for k, det in enumerate(found):
        where = f"{path}: detection {k}"
        if not isinstance(det, dict):
            raise DetectionsError(f"{where} is not an object")
        category_id = det.get("category_id")
        if not isinstance(category_id, int) or category_id not in labels:
            raise DetectionsError(
                f"{where} has category_id {category_id!r}, which the label set does not name"
            )
        image_id = det.get("image_id")
        frame = frame_of(image_id) if frame_of is not None else image_id
        if not isinstance(frame, int) or isinstance(frame, bool) or frame < 0:
            raise DetectionsError(f"{where} has image_id {image_id!r}, which names no frame")
        target = class_map.get(labels[category_id])
        if target is None:
            continue
        out.setdefault(frame, []).append(_detection(det, target, where))
    return out


def labels_from(categories: Any, path: Path) -> dict[int, str]:
    """A COCO "categories" list [{id, name}] as id -> name; DetectionsError naming path."""
    try:
        return {int(c["id"]): str(c["name"]) for c in categories}
    except (TypeError, KeyError, ValueError) as exc:
        raise DetectionsError(f"{path}: 'categories' must list objects with id and name") from exc


def _image_frames(
    images: Any, path: Path, first_frame_number: int
) -> Callable[[Any], int | None] | None:
    if images is None:
        return None
    table: dict[Any, int | None] = {}
    for entry in images:
        if not isinstance(entry, dict) or "id" not in entry or "file_name" not in entry:
            raise DetectionsError(f"{path}: each listed image needs an id and a file_name")
        table[entry["id"]] = _frame_of(str(entry["file_name"]), first_frame_number)

    def frame_of(image_id: Any) -> int | None:
        try:
            return table.get(image_id)
        except TypeError:  # an unhashable id (a list, say) names no image
            return None

    return frame_of


def _detection(det: Mapping[str, Any], target: str, where: str) -> VideoDetection:
    score = det.get("score", 1.0)
    bbox = det.get("bbox")
    ok_score = isinstance(score, (int, float)) and 0.0 <= float(score) <= 1.0
    if not ok_score:
        raise DetectionsError(f"{where} has score {score!r}, not a number in [0, 1]")
    try:
        box = tuple(float(v) for v in bbox)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        box = ()
    if len(box) != 4 or not all(math.isfinite(v) for v in box) or box[2] < 0 or box[3] < 0:
        raise DetectionsError(f"{where} has bbox {bbox!r}, not [x, y, width, height]")
    return VideoDetection(target, float(score), box, det.get("segmentation"))  # type: ignore[arg-type]


def load_detector(spec: str) -> Callable[[list[np.ndarray]], list[list[dict[str, Any]]]]:
    """The function ``module:function`` names. It takes a list of RGB frames (H, W, 3) uint8 at
    the video's resolution and returns, per frame, a list of detections: dicts with
    "category" (a name of the class map, or a COCO category id), "score", "bbox" [x, y, w, h]
    and optionally "mask" (an (H, W) bool array) or "segmentation" (COCO RLE or polygons)."""
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise DetectionsError(f"--detector {spec!r}: expected module:function")
    try:
        function = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise DetectionsError(f"--detector {spec!r}: cannot be imported ({exc})") from exc
    if not callable(function):
        raise DetectionsError(f"--detector {spec!r} is not callable")
    return function


def from_detector(
    results: Sequence[Any],
    frames: Sequence[int],
    spec: str,
    class_map: Mapping[str, str] | None = None,
    labels: Mapping[int, str] | None = None,
) -> FrameDetections:
    """A detector's per-frame results (as load_detector describes) for the frame indices."""
    class_map = DEFAULT_CLASS_MAP if class_map is None else class_map
    labels = COCO_CATEGORIES if labels is None else labels
    if not isinstance(results, Sequence) or len(results) != len(frames):
        got = len(results) if isinstance(results, Sequence) else type(results).__name__
        raise DetectionsError(f"detector {spec}: returned {got} results for {len(frames)} frames")
    out: FrameDetections = {}
    for frame, dets in zip(frames, results):
        for k, det in enumerate(dets or []):
            where = f"detector {spec}: frame {frame}, detection {k}"
            if not isinstance(det, dict):
                raise DetectionsError(f"{where} is not a dict")
            category = det.get("category")
            if isinstance(category, int) and not isinstance(category, bool):
                if category not in labels:
                    raise DetectionsError(f"{where}: category {category} is not in the label set")
                category = labels[category]
            if not isinstance(category, str):
                raise DetectionsError(f"{where}: category {category!r} is not a name or an id")
            target = class_map.get(category) or (category if category in CATEGORIES else None)
            if target is None:
                continue
            det = dict(det)
            mask = det.pop("mask", None)
            if mask is not None:
                det["segmentation"] = encode_mask(np.asarray(mask, bool))
            out.setdefault(int(frame), []).append(_detection(det, target, where))
    return out


def _mask_utils() -> Any:
    try:
        from pycocotools import mask as mask_utils
    except ImportError as exc:
        raise ImportError(
            "COCO masks need pycocotools: pip install -e '.[videos]' from the repository root"
        ) from exc
    return mask_utils


def encode_mask(mask: np.ndarray) -> dict[str, Any]:
    """COCO RLE of an (H, W) bool mask, JSON-able (counts as text)."""
    mask_utils = _mask_utils()

    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"size": [int(v) for v in rle["size"]], "counts": rle["counts"].decode("ascii")}


def _mask_of(det: VideoDetection, height: int, width: int) -> np.ndarray | None:
    """The detection's (H, W) bool mask in source pixels, or None when it has none."""
    seg = det.segmentation
    if not seg:
        return None
    mask_utils = _mask_utils()
    try:
        if isinstance(seg, list):  # polygons
            rle = mask_utils.merge(mask_utils.frPyObjects(seg, height, width))
        else:
            counts = seg["counts"]
            if isinstance(counts, list):  # uncompressed RLE
                rle = mask_utils.frPyObjects(seg, height, width)
            else:
                rle = {"size": seg["size"], "counts": counts.encode("ascii")}
            if list(rle["size"]) != [height, width]:
                raise DetectionsError(f"a {seg['size']} mask on a {height}x{width} video frame")
        with warnings.catch_warnings():  # pycocotools' own use of numpy's copy keyword
            warnings.simplefilter("ignore", DeprecationWarning)
            return mask_utils.decode(rle).astype(bool)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise DetectionsError(f"a segmentation pycocotools cannot decode ({exc})") from exc


def frame_arrays(
    detections: FrameDetections,
    source_index: np.ndarray,
    frames_in_video: int,
    width: int,
    height: int,
    crop: Any,
    rule: RewardRule,
    where: str,
) -> tuple[np.ndarray, np.ndarray]:
    """(det_score, det_area), each (T, 5) float32, for the kept frames source_index (T,).

    det_score: the class's best score in the frame; det_area: the fraction of the crop (the
    view the model sees) its detections of at least rule.min_score cover together (masks
    where given, else boxes). DetectionsError (naming where) when a detection names a frame
    past the video's end.
    """
    beyond = [f for f in detections if f >= frames_in_video]
    if beyond:
        raise DetectionsError(
            f"{where}: names frame {min(beyond)}, but the video has {frames_in_video} frames"
        )
    score = np.zeros((len(source_index), len(CATEGORIES)), np.float32)
    area = np.zeros_like(score)
    x0, y0, side = crop.x0, crop.y0, crop.side
    for t, frame in enumerate(source_index.tolist()):
        dets = detections.get(frame)
        if not dets:
            continue
        for c, name in enumerate(CATEGORIES):
            mine = [d for d in dets if d.category == name]
            if not mine:
                continue
            score[t, c] = max(d.score for d in mine)
            canvas = np.zeros((side, side), bool)
            for d in mine:
                if d.score < rule.min_score[name]:
                    continue
                try:
                    mask = _mask_of(d, height, width)
                except DetectionsError as exc:
                    raise DetectionsError(f"{where}: frame {frame}: {exc}") from exc
                if mask is not None:
                    canvas |= mask[y0 : y0 + side, x0 : x0 + side]
                    continue
                bx, by, bw, bh = d.bbox
                c0, r0 = max(math.floor(bx) - x0, 0), max(math.floor(by) - y0, 0)
                c1 = min(math.ceil(bx + bw) - x0, side)
                r1 = min(math.ceil(by + bh) - y0, side)
                if c1 > c0 and r1 > r0:
                    canvas[r0:r1, c0:c1] = True
            area[t, c] = canvas.mean()
    return score, area
