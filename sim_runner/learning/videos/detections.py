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
import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from client.vocabulary import CATEGORIES
from sim_runner.learning.labels.rewards import RewardRule
from sim_runner.learning.videos.coco_check import (
    DEFAULT_MAX_FILE_MB,
    MAX_FRAME,
    DetectionsError,
    check_box,
    check_segmentation,
    clipped_polygons,
    decode_rle,
    frame_number,
    number,
    read_json,
    show,
    whole,
)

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


def load_coco(
    path: str | Path,
    labels: Mapping[int, str] | None = None,
    class_map: Mapping[str, str] | None = None,
    images: str | Path | None = None,
    first_frame_number: int = 1,
    max_mb: float = DEFAULT_MAX_FILE_MB,
) -> FrameDetections:
    """The target-class detections of a COCO results file (a list of detections, or a dict
    with "annotations" and optionally "images" and "categories"), by frame index.

    labels: category id -> name (default the file's "categories", else COCO 2017's);
    class_map: name -> target class (default DEFAULT_CLASS_MAP); images: a COCO file whose
    "images" map image ids to file names ending in frame numbers (default the file's own);
    max_mb: the largest file read. DetectionsError naming the file for anything malformed
    (sim_runner.learning.videos.coco_check lists what is checked), an unknown category id or
    image id.
    """
    path = Path(path)
    found = read_json(path, max_mb)
    listed_images: Any = None
    if isinstance(found, dict):
        if labels is None and "categories" in found:
            labels = labels_from(found["categories"], path)
        listed_images = found.get("images")
        if listed_images is not None and not isinstance(listed_images, list):
            raise DetectionsError(f"{path}: 'images' is {show(listed_images)}, not a list")
        found = found.get("annotations")
    if not isinstance(found, list):
        raise DetectionsError(
            f"{path}: not COCO detections (a list of results, or a dict with 'annotations')"
        )
    if images is not None:
        images_file = Path(images)
        listed = read_json(images_file, max_mb)
        listed_images = listed.get("images") if isinstance(listed, dict) else listed
        if not isinstance(listed_images, list):
            raise DetectionsError(f"{images_file}: has no 'images' list")
        path_of_images = images_file
    else:
        path_of_images = path
    frame_of = _image_frames(listed_images, path_of_images, first_frame_number)
    labels = COCO_CATEGORIES if labels is None else labels
    class_map = DEFAULT_CLASS_MAP if class_map is None else class_map
    out: FrameDetections = {}
    for k, det in enumerate(found):
        where = f"{path}: detection {k}"
        if not isinstance(det, dict):
            raise DetectionsError(f"{where} is not an object")
        category_id = whole(det.get("category_id"))
        if category_id is None or category_id not in labels:
            raise DetectionsError(
                f"{where} has category_id {show(det.get('category_id'))}, which the label set "
                "does not name"
            )
        image_id = det.get("image_id")
        frame = frame_of(image_id) if frame_of is not None else whole(image_id)
        if frame is None or not 0 <= frame < MAX_FRAME:
            raise DetectionsError(f"{where} has image_id {show(image_id)}, which names no frame")
        target = class_map.get(labels[category_id])
        if target is None:
            continue
        out.setdefault(frame, []).append(_detection(det, target, where))
    return out


def labels_from(categories: Any, path: Path) -> dict[int, str]:
    """A COCO "categories" list [{id, name}] as id -> name; DetectionsError naming path."""
    ok = isinstance(categories, list) and all(
        isinstance(c, dict) and whole(c.get("id")) is not None and isinstance(c.get("name"), str)
        for c in categories
    )
    if not ok:
        raise DetectionsError(
            f"{path}: 'categories' must list objects with a whole-number id and a name"
        )
    return {c["id"]: c["name"] for c in categories}


def _image_frames(
    images: Any, path: Path, first_frame_number: int
) -> Callable[[Any], int | None] | None:
    if images is None:
        return None
    table: dict[int | str, int | None] = {}
    for entry in images:
        image_id = entry.get("id") if isinstance(entry, dict) else None
        name = entry.get("file_name") if isinstance(entry, dict) else None
        if not (whole(image_id) is not None or isinstance(image_id, str)) or not isinstance(
            name, str
        ):
            raise DetectionsError(
                f"{path}: each listed image needs an id (a whole number or a string) and a "
                f"file_name, not {show(entry)}"
            )
        table[image_id] = frame_number(name, first_frame_number)

    def frame_of(image_id: Any) -> int | None:
        if whole(image_id) is None and not isinstance(image_id, str):
            return None  # a list, a float, a bool: names no image
        return table.get(image_id)

    return frame_of


def _detection(det: Mapping[str, Any], target: str, where: str) -> VideoDetection:
    raw_score, bbox = det.get("score", 1.0), det.get("bbox")
    score = number(raw_score)
    if score is None or not 0.0 <= score <= 1.0:
        raise DetectionsError(f"{where} has score {show(raw_score)}, not a number in [0, 1]")
    box = check_box(bbox)
    if box is None:
        raise DetectionsError(f"{where} has bbox {show(bbox)}, not [x, y, width, height]")
    segmentation = det.get("segmentation")
    why = check_segmentation(segmentation)
    if why is not None:
        raise DetectionsError(f"{where} has {why}")
    return VideoDetection(target, score, box, segmentation)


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
            mask = det.get("mask")
            det = {key: _plain(v) for key, v in det.items() if key != "mask"}
            if mask is not None:
                det["segmentation"] = encode_mask(np.asarray(mask, bool))
            out.setdefault(int(frame), []).append(_detection(det, target, where))
    return out


def _plain(value: Any) -> Any:
    """A detector's numpy value (a float32 score, an array box) as the JSON value a file holds."""
    return value.tolist() if isinstance(value, (np.ndarray, np.generic)) else value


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
    """The detection's (H, W) bool mask in source pixels, or None when it has none. Polygons
    are clipped to the frame before pycocotools rasterises them; RLE is decoded here."""
    seg = det.segmentation
    if not seg:
        return None
    try:
        if isinstance(seg, dict):
            return decode_rle(seg, height, width)
        polygons = clipped_polygons(seg, height, width)
        if not polygons:
            return np.zeros((height, width), bool)
        mask_utils = _mask_utils()
        rle = mask_utils.merge(mask_utils.frPyObjects(polygons, height, width))
        with warnings.catch_warnings():  # pycocotools' own use of numpy's copy keyword
            warnings.simplefilter("ignore", DeprecationWarning)
            return mask_utils.decode(rle).astype(bool)
    except (KeyError, TypeError, ValueError) as exc:
        raise DetectionsError(f"a segmentation that cannot be decoded ({exc})") from exc


def check_frames(detections: FrameDetections, frames_in_video: int, where: str) -> None:
    """DetectionsError (naming where) when a detection names a frame past the video's end."""
    beyond = [f for f in detections if f >= frames_in_video]
    if beyond:
        raise DetectionsError(
            f"{where}: names frame {min(beyond)}, but the video has {frames_in_video} frames"
        )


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
    check_frames(detections, frames_in_video, where)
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
