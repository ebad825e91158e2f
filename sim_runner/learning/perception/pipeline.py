"""``train-trunk`` end to end: frames, supervised training, the trunk file, the probe, a report.

Writes into the output folder: trunk.pt (the trunk file, see weights), report.json (data
sizes, losses, throughput, time, machine, the probe), loss.png and loss.csv, and state.pt
(what ``--resume`` continues from). Frame sets are cached in the cache folder (default: the
output folder), named by what makes them, so runs that differ only in training options share
them.
"""

from __future__ import annotations

import json
import platform
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sim_runner.embedded.looks import KINDS
from sim_runner.learning.formats import write_csv
from sim_runner.learning.perception.frames import FrameSet, FrameSpec, cached_frames
from sim_runner.learning.perception.linear_probe import probe_trunk
from sim_runner.learning.perception.model import PerceptionNet, seeded_net
from sim_runner.learning.perception.training import (
    PerceptionTrainer,
    TrainConfig,
    evaluate,
    plot_losses,
)
from sim_runner.learning.perception.weights import (
    TrunkWeightsError,
    read_kind_head,
    read_trunk_weights,
    save_trunk,
    weights_record,
)
from sim_runner.machine import cpu_name

TRUNK_FILE = "trunk.pt"


@dataclass(frozen=True)
class PretrainOptions:
    """One run. train / val: the frame sets (train houses to learn from, val houses for the
    val loss and the probe); probe_frames: train frames the probe fits on (0: no probe);
    cache_dir: where frame sets are kept (None: out); threads: torch threads (None: as set);
    init: a trunk file (or torchvision's ResNet-18 file) the network starts from instead of
    its seeded initialisation, with the file's kind head when it has one."""

    out: Path
    train: FrameSpec = field(default_factory=FrameSpec)
    val: FrameSpec = field(default_factory=lambda: FrameSpec(split="val", frames=500))
    config: TrainConfig = field(default_factory=TrainConfig)
    probe_frames: int = 2000
    cache_dir: Path | None = None
    resume: bool = False
    threads: int | None = None
    init: Path | None = None
    progress: bool = True
    command: str = ""


def pretrain(opts: PretrainOptions) -> dict[str, Any]:
    """Run it all; returns the report (also written to out/report.json)."""
    if opts.train.split != "train":
        raise ValueError(f"perception pretraining learns from train houses, not {opts.train.split}")
    if opts.threads:
        torch.set_num_threads(opts.threads)
    out = Path(opts.out)
    out.mkdir(parents=True, exist_ok=True)
    cache = Path(opts.cache_dir or out)
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    train = cached_frames(opts.train, cache, progress=opts.progress)
    val = cached_frames(opts.val, cache, progress=opts.progress)
    timings["frames_s"] = time.perf_counter() - t0

    trainer = _train(opts, train, val, timings)
    info = {
        "kinds": list(KINDS),
        "input_size": [opts.train.input_size] * 2,
        "frames": asdict(opts.train),
        "config": opts.config.to_dict(),
        "epochs_done": trainer.epoch,
        "command": opts.command,
    }
    if opts.init is not None:
        info["init"] = weights_record(opts.init)
    trunk_path = save_trunk(out / TRUNK_FILE, trainer.net.trunk, info, trainer.net.kinds)
    plot_losses(trainer.history, out / "loss.png", "perception pretraining")
    write_csv(out / "loss.csv", trainer.history["train"])

    report = _report(opts, train, val, trainer, trunk_path)
    if val.rgb_paint is not None:
        report["paint_share"] = compare_paint(trunk_path, train, val, opts)
    if opts.probe_frames > 0:
        t = time.perf_counter()
        report["probe"] = compare_trunks(trunk_path, train, val, opts)
        timings["probe_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t0
    report["timings_s"] = {k: round(v, 1) for k, v in timings.items()}
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {trunk_path}; report {out / 'report.json'}")
    return report


def _train(
    opts: PretrainOptions, train: FrameSet, val: FrameSet, timings: dict[str, float]
) -> PerceptionTrainer:
    cfg = opts.config
    net = seeded_net(len(train.kinds), depth_head=cfg.depth_weight > 0, seed=cfg.seed)
    if opts.init is not None:
        start_from(net, opts.init, train.kinds)
    trainer = PerceptionTrainer(net, train, val, cfg)
    state = Path(opts.out) / "state.pt"
    if opts.resume and state.is_file():
        trainer.load(state)
        print(f"resumed after epoch {trainer.epoch} (step {trainer.step})", file=sys.stderr)
    t = time.perf_counter()
    trainer.fit(progress=opts.progress, checkpoint=state)
    timings["train_s"] = time.perf_counter() - t
    return trainer


def start_from(net: PerceptionNet, path: Path, kinds: tuple[str, ...]) -> bool:
    """Load a trunk file's (or torchvision's file's) trunk into net, and its kind head when it
    has one naming every kind (True then); TrunkWeightsError for another file."""
    state, _ = read_trunk_weights(path)  # every key checked; num_batches_tracked may be absent
    net.trunk.load_state_dict(state, strict=False)
    try:
        weight, bias = read_kind_head(path, kinds)
    except TrunkWeightsError:
        return False
    with torch.no_grad():
        net.kinds.weight.copy_(weight)
        net.kinds.bias.copy_(bias)
    return True


def frozen_trunk(
    weights: Path | str | None, train: FrameSet, input_size: int, seed: int = 0
) -> torch.nn.Module:
    """A trunk as the training pipeline freezes it (training.features.make_network: seeded,
    weights loaded when given, BatchNorm statistics re-estimated on train's frames)."""
    from sim_runner.learning.training.features import TrunkSpec, make_network

    spec = TrunkSpec(
        seed=seed,
        input_size=(input_size, input_size),
        weights=None if weights is None else str(weights),
        bn_images=min(4096, len(train)),
    )
    return make_network(spec, iter(train.rgb)).trunk


def _frozen_trunks(trunk_path: Path, train: FrameSet, opts: PretrainOptions) -> dict[str, Any]:
    """The random and the learned trunk, each as the training pipeline freezes it."""
    size, seed = opts.train.input_size, opts.config.seed
    return {
        name: frozen_trunk(weights, train, size, seed)
        for name, weights in (("random", None), ("learned", trunk_path))
    }


def compare_paint(
    trunk_path: Path, train: FrameSet, val: FrameSet, opts: PretrainOptions
) -> dict[str, float]:
    """The paint share (training.paint_share) of the random and the learned frozen trunk on
    the val frames and their repainted twins: how much of the features the walls' and floors'
    paint explains."""
    trunks = _frozen_trunks(trunk_path, train, opts)
    shares = {name: trunk_paint_share(trunk, val) for name, trunk in trunks.items()}
    print(f"paint share on val houses: learned {shares['learned']} vs random {shares['random']}")
    return shares


@torch.inference_mode()
def trunk_paint_share(trunk: torch.nn.Module, frames: FrameSet, batch_size: int = 128) -> float:
    """The mean paint share of a trunk (eval mode) over a set's views and repainted twins."""
    from sim_runner.learning.perception.model import to_input
    from sim_runner.learning.perception.training import paint_share

    if frames.rgb_paint is None:
        raise ValueError("the frames have no repainted twins")
    trunk.eval()
    shares = []
    for i in range(0, len(frames), batch_size):
        a = to_input(torch.from_numpy(frames.rgb[i : i + batch_size]))
        b = to_input(torch.from_numpy(frames.rgb_paint[i : i + batch_size]))
        shares.append(float(paint_share(trunk(a), trunk(b))))
    return round(float(np.mean(shares)), 4)


def compare_trunks(
    trunk_path: Path, train: FrameSet, val: FrameSet, opts: PretrainOptions
) -> dict[str, Any]:
    """The linear probe of the learned trunk against the random one, each made as the training
    pipeline makes its frozen trunk (_frozen_trunks), and of the cells' colour statistics
    alone."""
    from sim_runner.learning.perception.linear_probe import colour_probe

    rng = np.random.default_rng(opts.config.seed)
    pick = np.sort(rng.permutation(len(train))[: opts.probe_frames])
    fit_on = train.subset(pick)
    result: dict[str, Any] = {"min_share": opts.config.min_share, "fit_frames": len(fit_on)}
    for name, trunk in _frozen_trunks(trunk_path, train, opts).items():
        result[name] = probe_trunk(trunk, fit_on, val, opts.config.min_share)
    result["colour"] = colour_probe(fit_on, val, opts.config.min_share)
    r, lrn, c = result["random"], result["learned"], result["colour"]
    print(
        f"probe on val houses: mean AP learned {lrn['mean_ap']} vs random {r['mean_ap']}, "
        f"colour statistics {c['mean_ap']} (chance {r['chance_map']}); mean AUC "
        f"{lrn['mean_auc']} vs {r['mean_auc']}, {c['mean_auc']}"
    )
    for test in ("hue_shifted", "hue_free"):
        print(
            f"  {test}: mean AP learned {lrn[test]['mean_ap']} vs random {r[test]['mean_ap']}, "
            f"colour statistics {c[test]['mean_ap']}"
        )
    return result


def _report(
    opts: PretrainOptions,
    train: FrameSet,
    val: FrameSet,
    trainer: PerceptionTrainer,
    trunk_path: Path,
) -> dict[str, Any]:
    cfg = opts.config
    history = trainer.history
    return {
        "command": opts.command,
        "trunk": str(trunk_path),
        "data": {"train": train.summary(cfg.min_share), "val": val.summary(cfg.min_share)},
        "frames": {"train": asdict(opts.train), "val": asdict(opts.val)},
        "config": cfg.to_dict(),
        "epochs": trainer.epoch,
        "steps": trainer.step,
        "losses": {
            "train_first": history["train"][0] if history["train"] else None,
            "train_last": history["train"][-1] if history["train"] else None,
            "val": history["val"],
            "val_final": evaluate(trainer.net, val, cfg),
        },
        "throughput": {
            "train_images_per_s": round(trainer.images_per_s, 2),
            "train_s": round(trainer.train_s, 1),
            "epoch_s_per_1000_frames": round(1000 / max(trainer.images_per_s, 1e-9), 1),
        },
        "machine": {
            "cpu": cpu_name(),
            "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__,
            "python": platform.python_version(),
        },
    }
