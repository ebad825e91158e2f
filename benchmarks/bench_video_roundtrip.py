"""The video round trip: rendered tours -> MP4 + COCO JSON -> ingest, against the tours directly.

    python benchmarks/bench_video_roundtrip.py --tours data/tours --videos data/videos \
        --active data/active [--runs RUN_DIRECT RUN_VIDEOS] [--codecs WORK] [--json out.json]

--videos is ``videos ingest`` of ``videos export --tours`` (the same tours, default settings).
It reports:

1. **Steps and segments**: the ingested frames and segments against the tours' steps and tours;
   how many ingested frames are a step's frame (export.json says which video frames are).
2. **Rewards**: on those frames, the ingested rewards (the ideal detector's COCO masks, the
   reward rule) against the tours' noise-free rewards on the front view: frames that differ.
3. **Pseudo-actions**: one trunk (BatchNorm statistics from the active frames) and one inverse
   model (trained on the active frames' true actions: 30 epochs, Adam 1e-3) label both; on the
   video transitions between two consecutive steps of a tour, the share they label alike
   (what the codec flips), and the accuracy against the tours' true actions.
4. With --codecs WORK: the trunk and inverse model are those of the ``train --tours`` run whose
   work folder is WORK, and the same agreement is measured for four codec settings (lossless
   and crf 18, each with colour at full and half resolution) on every 10th tour.
5. With --runs: the paired per-episode SPL and success differences of two ``eval`` runs (a
   model trained from the tours' front views with true detections, and one trained from the
   ingested videos, same budget), with 95% bootstrap intervals that resample houses.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sim_runner.learning.labels.inverse_model import InverseConfig, predict_actions, train_inverse
from sim_runner.learning.labels.pseudo_labels import LabelConfig, frame_rewards
from sim_runner.learning.tours.data import load_tours
from sim_runner.learning.training.features import TrunkSpec, extract_features, make_network


def align(tours: Any, videos: Any) -> np.ndarray:
    """(N_videos,) the tours' global step of each ingested frame, -1 where none: a frame is a
    step's when its source frame is one of the step frames export.json lists for its video
    (a false cut restarts the sampling between steps)."""
    listing_path = Path(videos.manifest["scenes"][0]).parent / "export.json"
    listing = json.loads(listing_path.read_text())
    by_video = {v["video"]: v for v in listing["videos"]}
    out = np.full(len(videos), -1, np.int64)
    for k, scene in enumerate(videos.manifest["scenes"]):
        entry = by_video[Path(scene).name]
        steps = np.flatnonzero(tours.tour == entry["tour"])
        where = {f: i for i, f in enumerate(entry["step_frames"])}
        rows = np.arange(videos.offsets[k], videos.offsets[k + 1])
        for r in rows:
            i = where.get(int(videos.source_frame[r]))
            if i is not None:
                out[r] = steps[i]
    return out


def labeller(
    tours: Any, active: Any, work: Path | None, inverse_path: Path | None = None
) -> tuple[Any, Any, dict[str, Any]]:
    """(trunk network, inverse model, its report): a ``train --tours`` run's, cached in work
    (its seed-0 trunk at 96 px, BatchNorm statistics from the tours, as train makes it; the
    inverse model at inverse_path, else the one trained on clean active frames), or
    without work, made here: BatchNorm statistics from the active frames and 30 epochs at 1e-3
    on their true actions."""
    from sim_runner.learning.labels.inverse_model import load_inverse
    from sim_runner.learning.training.features import trunk_fingerprint
    from sim_runner.learning.training.pipeline import bn_frames

    if work is not None:
        net = make_network(TrunkSpec(input_size=(96, 96), bn_images=4096), bn_frames(tours, 4096))
        if inverse_path is None:
            found = work.glob(f"inverse-{trunk_fingerprint(net)}-*.pt")
            inverse_path = next(f for f in sorted(found) if "-crf" not in f.name)
        inverse, _, report = load_inverse(inverse_path)
        return net, inverse, report
    frames = active.rgb(range(min(4096, len(active))))[:, 0]
    net = make_network(TrunkSpec(input_size=(96, 96), bn_images=4096), list(frames))
    with tempfile.TemporaryDirectory() as tmp:
        f_active = extract_features(net, active, Path(tmp) / "a.npy", views=(0,))
        inverse, report = train_inverse(f_active, active, InverseConfig(epochs=30, lr=1e-3))
    return net, inverse, report


def _labels(net: Any, inverse: Any, data: Any, path: Path, views: tuple[int, ...] | None) -> Any:
    return predict_actions(inverse, extract_features(net, data, path, views=views), data, (0,))


def tour_labels(net: Any, inverse: Any, tours: Any, work: Path | None, tmp: Path) -> np.ndarray:
    """(N,) the inverse model's pseudo-actions of the tours' front views (their features from
    the train run's cache in work when there is one)."""
    from sim_runner.learning.training.features import trunk_fingerprint

    path = tmp / "t.npy"
    views: tuple[int, ...] | None = (0,)
    if work is not None:
        path, views = work / f"features-tours-{trunk_fingerprint(net)}.npy", None
    features = extract_features(net, tours, path, views=views)
    return predict_actions(inverse, features, tours, (0,))[:, 0]


def pseudo_action_agreement(
    tours: Any, videos: Any, step: np.ndarray, net: Any, inverse: Any, a: np.ndarray, tmp: Path
) -> dict[str, Any]:
    """The inverse model's labels of the tours' front views (a) against its labels of the
    ingested frames, on the video transitions whose two frames are two consecutive steps of
    one tour."""
    b = _labels(net, inverse, videos, tmp / "v.npy", None)[:, 0]
    n = np.flatnonzero(videos.action != -1)  # video transitions n -> n + 1
    ok = (step[n] >= 0) & (step[n + 1] == step[n] + 1) & (tours.action[step[n]] >= 0)
    n, g = n[ok], step[n[ok]]
    moved = tours.action >= 0
    return {
        "video_transitions": int((videos.action != -1).sum()),
        "tour_transitions": int(moved.sum()),
        "compared": len(n),
        "agreement": float((a[g] == b[n]).mean()),
        "accuracy_tours": float((a[moved] == tours.action[moved]).mean()),
        "accuracy_videos_compared": float((b[n] == tours.action[g]).mean()),
    }


#: The codec settings --codecs compares: (crf, chroma), lossless first, a phone's last.
CODECS = ((0, "yuv444p"), (18, "yuv444p"), (0, "yuv420p"), (18, "yuv420p"))


def codec_agreement(
    tours: Any, net: Any, inverse: Any, labels: np.ndarray, every: int, out: Path
) -> dict:
    """Pseudo-action agreement and pixel error per codec setting, on every `every`-th tour
    re-exported and ingested."""
    from sim_runner.learning.videos.export import export_tours
    from sim_runner.learning.videos.ingest import ingest_videos

    ids = np.unique(tours.tour)[::every].tolist()
    rows: dict[str, Any] = {"tours": len(ids)}
    for crf, chroma in CODECS:
        name = f"crf{crf}-{chroma}"
        export_tours(tours.root, out / name / "mp4", crf=crf, chroma=chroma, tours=ids)
        ingest_videos([out / name / "mp4"], out / name / "videos")
        videos = load_tours(out / name / "videos")
        step = align(tours, videos)
        found = pseudo_action_agreement(tours, videos, step, net, inverse, labels, out / name)
        rows[name] = {k: found[k] for k in ("compared", "agreement", "accuracy_videos_compared")}
        kept = np.flatnonzero(step >= 0)
        error = np.abs(videos.rgb(kept)[:, 0].astype(int) - tours.rgb(step[kept])[:, 0])
        rows[name]["mean_abs_error"] = float(error.mean())
        size = sum(f.stat().st_size for f in (out / name / "mp4").glob("*.mp4"))
        rows[name]["bytes_per_frame"] = size / max(len(videos), 1)
        print(name, rows[name], flush=True)
    return rows


def paired(run_a: Path, run_b: Path) -> dict[str, Any]:
    """b - a per episode (same episodes): ``report --paired``'s comparison, without its rows."""
    from sim_runner.paired import paired_comparison
    from sim_runner.report import read_jsonl

    result = paired_comparison(
        read_jsonl(run_a / "episodes.jsonl"), read_jsonl(run_b / "episodes.jsonl")
    )
    return {k: v for k, v in result.items() if k != "rows"}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--tours", type=Path, required=True)
    p.add_argument("--videos", type=Path, required=True)
    p.add_argument("--active", type=Path, required=True)
    p.add_argument("--runs", type=Path, nargs=2, metavar=("DIRECT", "VIDEOS"))
    p.add_argument(
        "--codecs",
        type=Path,
        metavar="WORK",
        help="label with the trunk and inverse model cached in WORK (the --work of a `train "
        "--tours` run on these tours), and compare codec settings on every 10th tour",
    )
    p.add_argument(
        "--inverse",
        type=Path,
        help="with --codecs: this inverse model of WORK (e.g. one trained with "
        "--active-codec) instead of the one trained on clean active frames",
    )
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    torch.set_num_threads(2)
    tours, videos, active = load_tours(args.tours), load_tours(args.videos), load_tours(args.active)
    step = align(tours, videos)
    aligned = step >= 0
    direct = frame_rewards(tours, LabelConfig(true_detections=True))[:, 0]
    ingested = frame_rewards(videos, LabelConfig(views=(0,)))[:, 0]
    row: dict[str, Any] = {
        "steps": {"tours": len(tours), "videos": len(videos), "aligned": int(aligned.sum())},
        "segments": {"tours": int(np.unique(tours.tour).size), "videos": videos.manifest["tours"]},
        "rewards": {
            "aligned_frames_differing": int(
                (direct[step[aligned]] != ingested[aligned]).any(axis=1).sum()
            ),
            "rewarded": {"tours": direct.sum(0).tolist(), "videos": ingested.sum(0).tolist()},
        },
    }
    net, inverse, report = labeller(tours, active, args.codecs, args.inverse)
    row["inverse"] = {
        "from": str(args.inverse or args.codecs or "made here"),
        "heldout_accuracy": report.get("heldout_accuracy"),
    }
    with tempfile.TemporaryDirectory() as tmp:
        labels = tour_labels(net, inverse, tours, args.codecs, Path(tmp))
        row["pseudo_actions"] = pseudo_action_agreement(
            tours, videos, step, net, inverse, labels, Path(tmp)
        )
        print("pseudo_actions", json.dumps(row["pseudo_actions"]), flush=True)
        if args.codecs:
            row["codecs"] = codec_agreement(tours, net, inverse, labels, 10, Path(tmp))
    if args.runs:
        row["paired_eval"] = paired(*args.runs)
    print(json.dumps(row, indent=2))
    if args.json:
        args.json.write_text(json.dumps(row, indent=2) + "\n")


if __name__ == "__main__":
    main()
