"""The value function from videos, end to end (``python -m sim_runner train``:
sim_runner.commands.train).

Stages, each cached in the work folder so a rerun picks up where it stopped:

1. the frozen trunk (seeded initialisation or ``--trunk-weights``; BatchNorm statistics
   re-estimated on the tours) and its features for every view of every step of the tours
   (V_syn, E_video), of the active frames (E_train) and of the tours' repainted twins
   (``--twins``, the learned views only; training.twins);
2. the inverse model, trained on the active frames' true actions; its held-out accuracy;
3. pseudo-labels for the tours: actions from the inverse model, rewards from the detector on
   the after-frame, terminal = reward (Table S6's switches replace any of them by the truth);
4. offline Q-learning of the head (double DQN; ``--returns``: TD(0), n-step or Monte
   Carlo), or with ``--supervision strong`` a regression on gamma^(d / 0.25) from the
   labeled maps (a baseline);
5. the checkpoint (the whole Q-network, float16 weights), a learning curve, a report;
6. the checkpoint's semantic checks (``--semantic-checks HOUSES``; training.checks).
"""

from __future__ import annotations

import contextlib
import json
import platform
import sys
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from service.model.qnetwork import QNetwork
from sim_runner.learning.formats import write_csv
from sim_runner.learning.perception.weights import trunk_file_error, weights_record
from sim_runner.learning.training.checks import checks_after_training
from sim_runner.learning.training.features import (
    TrunkSpec,
    extract_features,
    make_network,
    save_half,
    spec_dict,
    trained_metadata,
    trunk_fingerprint,
)
from sim_runner.learning.training.provenance import command_line, git_commit, video_sources
from sim_runner.learning.training.qlearning import (
    HeadOnly,
    QConfig,
    QTrainer,
    discount_value,
    head_parameters,
    plot_learning_curve,
)
from sim_runner.learning.training.twins import check_twin_sets, twin_cache, twin_transitions
from sim_runner.options import options_from

#: The ablations' switches (TrainOptions fields): each replaces a label by the tours' ground truth.
TRUTHS = ("true_actions", "true_detections", "true_rewards")


@dataclass(frozen=True)
class TrainOptions:
    """One training run: the ``train`` command's options (its --help says what each is);
    active_codec is a CodecSetting (sim_runner.learning.videos.codec) or None."""

    tours: Path | None
    videos: Path | None
    video_share: float | None
    active: Path | None
    active_codec: Any
    out: Path
    work: Path | None
    supervision: str
    true_actions: bool
    true_detections: bool
    true_rewards: bool
    views: tuple[int, ...]
    input_size: int
    trunk_weights: Path | None
    bn_images: int
    object_head: bool
    inverse_epochs: int
    inverse_lr: float
    gamma: float
    lr: float
    batch_size: int
    steps: int
    target_sync: int
    log_every: int
    checkpoint_every: int
    seed: int
    threads: int
    resume: bool
    semantic_checks: int = 0
    returns: str = "double_dqn"
    n_step: int = QConfig.n_step
    cell_head: bool = False
    twins: tuple[Path, ...] = ()


def bn_frames(tours: Any, limit: int, stride: int = 7) -> Iterator[np.ndarray]:
    """Frames for the BatchNorm statistics: every view of every stride-th step, up to limit."""
    seen = 0
    for start, rgb in tours.iter_rgb(256):
        for k in range(len(rgb)):
            if (start + k) % stride:
                continue
            for view in rgb[k]:
                yield view
                seen += 1
                if seen >= limit:
                    return


def strong_targets(tours: Any, gamma: float) -> dict[str, np.ndarray]:
    """Regression data of the strong-supervision baseline: every (step, view) frame with the
    value gamma^(d / 0.25) of its direction (tours.geodesic_view, labeled maps)."""
    gv = np.asarray(tours.geodesic_view, np.float64)  # (N, V, 5)
    n, v, c = gv.shape
    return {
        "before": np.arange(n * v, dtype=np.int64),
        "target": discount_value(gv.reshape(n * v, c), gamma),
    }


@dataclass
class _Run:
    """One train() call as its stages see it: the options, the cache folder, the report being
    built and the wall time of each stage so far."""

    options: TrainOptions
    work: Path
    report: dict[str, Any]
    timings: dict[str, float] = field(default_factory=dict)

    @contextlib.contextmanager
    def timed(self, key: str) -> Iterator[None]:
        """Record the wall time of the block in timings[key] (not when it raises)."""
        t = time.perf_counter()
        yield
        self.timings[key] = time.perf_counter() - t


@dataclass
class _Inputs:
    """What the trunk stage hands on: the tours, the frozen trunk (inside the Q-network) and
    the features of every view of the tours and of the active frames' front views."""

    tours: Any
    spec: TrunkSpec
    net: QNetwork
    fingerprint: str
    features: np.ndarray | None
    active: Any = None
    active_features: np.ndarray | None = None
    videos: Any = None
    video_features: np.ndarray | None = None
    twin_features: list[np.ndarray] = field(default_factory=list)

    def table(self) -> torch.Tensor:
        """Every frame's features as one (rows, C, fh, fw) table: the tours' (step-major, all
        views), then the videos', then each twin set's; transitions index its rows."""
        feats = (self.features, self.video_features, *self.twin_features)
        parts = [f for f in feats if f is not None]
        flat = [np.asarray(f).reshape(-1, *f.shape[2:]) for f in parts]
        # A copy either way: the features are read-only memory maps of the cache files.
        return torch.from_numpy(np.array(flat[0]) if len(flat) == 1 else np.concatenate(flat))

    def tour_rows(self) -> int:
        """The table's rows from the tours (the videos' start there)."""
        return 0 if self.features is None else int(np.prod(self.features.shape[:2]))

    def twin_offset(self, k: int = 0) -> int:
        """The table's first row of twin set k (after the tours', the videos' and sets < k)."""
        before = [f for f in (self.video_features, *self.twin_features[:k]) if f is not None]
        return self.tour_rows() + sum(int(np.prod(f.shape[:2])) for f in before)


def train(options: TrainOptions) -> dict:
    """Run the stages; returns the report (also written to out/report.json)."""
    t_all = time.perf_counter()
    _check_sources(options)
    out: Path = options.out
    out.mkdir(parents=True, exist_ok=True)
    work: Path = options.work or out / "work"
    work.mkdir(parents=True, exist_ok=True)
    # Feature extraction (big convolutions) uses every core; the small head and inverse model
    # train fastest on options.threads (1 by default: more threads only add synchronisation,
    # and oversubscribed cores make them many times slower).
    extract_threads = torch.get_num_threads()
    torch.manual_seed(options.seed)
    run = _Run(options, work, {"command": command_line(), "args": _jsonable(vars(options))})
    report, timings = run.report, run.timings

    inputs = _trunk_and_features(run)
    torch.set_num_threads(options.threads or extract_threads)
    table = inputs.table()
    data, mode, labels_info = _training_data(run, inputs)
    report["labels"] = labels_info
    trainer, history = _fit_head(run, inputs.net, table, data, mode)

    timings["total_s"] = time.perf_counter() - t_all
    training = _training_metadata(run, inputs, trainer, data, labels_info)
    metadata = trained_metadata(inputs.net, training)  # the datasets' classes: the server's
    checkpoint = save_half(out / "vlv-qnet.pt", inputs.net, metadata)
    if options.semantic_checks > 0:
        command = f"python -m sim_runner semantic-checks --checkpoint {checkpoint}"
        with run.timed("semantic_checks_s"):
            report["semantic_checks"] = checks_after_training(
                checkpoint, inputs.tours, options.semantic_checks, out / "semantic-checks", command
            )
    report.update({"timings_s": timings, "checkpoint": str(checkpoint), "training": training})
    report["final"] = history[-1] if history else {}
    (out / "report.json").write_text(json.dumps(_jsonable(report), indent=2) + "\n")
    size_mb = checkpoint.stat().st_size / 1e6
    print(
        f"wrote {checkpoint} ({size_mb:.1f} MB) after {trainer.state.step} steps in "
        f"{timings['total_s']:.0f} s; report {out / 'report.json'}"
    )
    return report


def _check_sources(options: TrainOptions) -> None:
    """SystemExit for a combination of sources and options that cannot train."""
    if options.tours is None and options.videos is None:
        raise SystemExit("error: give --tours, --videos or both: the data to learn from")
    if options.videos is not None:
        truths = [f"--{k.replace('_', '-')}" for k in TRUTHS if getattr(options, k)]
        if truths:
            raise SystemExit(f"error: {', '.join(truths)}: videos carry no ground truth")
        if options.supervision != "vlv":
            raise SystemExit("error: --supervision strong needs the tours' maps; videos have none")
    if options.active_codec is not None and (options.true_actions or options.supervision != "vlv"):
        raise SystemExit("error: --active-codec trains the inverse model, which this run has not")
    if options.trunk_weights is not None and (why := trunk_file_error(options.trunk_weights)):
        raise SystemExit(f"error: --trunk-weights: {why}")
    if options.twins and (options.tours is None or options.videos is not None):
        raise SystemExit("error: --twins are the --tours drawn again: give --tours, no --videos")
    if options.twins and options.supervision != "vlv":
        raise SystemExit("error: --twins is for value learning (--supervision vlv)")
    if options.video_share is not None:
        if options.tours is None or options.videos is None:
            raise SystemExit("error: --video-share mixes --tours and --videos: give both")
        if not 0.0 < options.video_share < 1.0:
            raise SystemExit(f"error: --video-share must be in (0, 1), got {options.video_share}")


def _open_dataset(path: Path, videos: bool) -> Any:
    from sim_runner.learning.tours.data import load_tours

    try:
        data = load_tours(path)
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from exc
    if data.is_video != videos:
        given, other = ("--videos", "--tours") if videos else ("--tours", "--videos")
        kind = "rendered tours" if videos else "ingested from videos"
        raise SystemExit(f"error: {given} {path} is {kind}: pass it as {other}")
    return data


def _bn_source(tours: Any, videos: Any, limit: int) -> Iterator[np.ndarray]:
    """BatchNorm frames from the tours and the videos, half each when both are given."""
    if tours is None or videos is None:
        yield from bn_frames(tours if videos is None else videos, limit)
        return
    yield from bn_frames(tours, limit // 2)
    yield from bn_frames(videos, limit - limit // 2)


def _trunk_and_features(run: _Run) -> _Inputs:
    """Stage 1: the trunk (BatchNorm statistics from the tours and videos) and the cached
    features of the tours, the videos, and the active frames when the inverse model will
    need them."""
    options, work = run.options, run.work
    tours = _open_dataset(options.tours, videos=False) if options.tours else None
    videos = _open_dataset(options.videos, videos=True) if options.videos else None
    spec = TrunkSpec(
        seed=options.seed,
        input_size=(options.input_size, options.input_size),
        weights=str(options.trunk_weights) if options.trunk_weights else None,
        bn_images=options.bn_images,
        object_head=options.object_head,
        cell_head=options.cell_head,
    )
    classes = {d.classes for d in (tours, videos) if d is not None}
    if len(classes) > 1:
        raise SystemExit(f"error: the tours and the videos name different classes: {classes}")
    with run.timed("trunk_s"):
        net = make_network(spec, _bn_source(tours, videos, spec.bn_images), *classes)
    fingerprint = trunk_fingerprint(net)
    print(f"trunk {fingerprint}: {spec}", file=sys.stderr)

    inputs = _Inputs(tours, spec, net, fingerprint, None, videos=videos)
    if tours is not None:
        with run.timed("features_tours_s"):
            inputs.features = extract_features(
                net, tours, work / f"features-tours-{fingerprint}.npy"
            )
    if videos is not None:
        with run.timed("features_videos_s"):
            inputs.video_features = extract_features(
                net, videos, work / f"features-videos-{fingerprint}.npy"
            )
    if options.twins:
        sets = [_open_dataset(path, videos=False) for path in options.twins]
        try:
            run.report["twins"] = check_twin_sets(tours, sets)
        except ValueError as exc:
            raise SystemExit(f"error: --twins: {exc}") from exc
        with run.timed("features_twins_s"):
            inputs.twin_features = [
                extract_features(
                    net,
                    twins,
                    work / twin_cache(fingerprint, info["paint_draw"]),
                    views=options.views,
                )
                for twins, info in zip(sets, run.report["twins"])
            ]
    if options.supervision == "vlv" and not options.true_actions:
        if options.active is None:
            raise SystemExit("--active is needed for the inverse model (or --true-actions)")
        inputs.active = _open_dataset(options.active, videos=False)
        name = f"features-active-{fingerprint}"
        if options.active_codec is not None:
            from sim_runner.learning.videos.codec import CodedTours

            inputs.active = CodedTours(inputs.active, options.active_codec)
            name += f"-{options.active_codec.tag}"
        with run.timed("features_active_s"):
            inputs.active_features = extract_features(
                net, inputs.active, work / f"{name}.npy", views=(0,)
            )
    return inputs


def _training_data(run: _Run, inputs: _Inputs) -> tuple[Any, str, dict[str, Any]]:
    """Stages 2-3: (data, Q-learning mode, labels info). vlv: transitions labelled by the
    inverse model's pseudo-actions (or the true ones), the tours' and the videos' over one
    table, mixed at --video-share when given; strong: regression targets."""
    from sim_runner.learning.labels.pseudo_labels import (
        LabelConfig,
        build_transitions,
        concat_transitions,
        label_report,
        mix_index,
    )

    options = run.options
    if options.supervision != "vlv":
        labels_info = {"targets": "gamma^(geodesic_view / 0.25)", "gamma": options.gamma}
        return strong_targets(inputs.tours, options.gamma), "regress", labels_info
    from sim_runner.learning.labels.rewards import class_thresholds

    label_cfg = LabelConfig(
        thresholds=class_thresholds(inputs.net.classes),
        views=tuple(options.views),
        true_actions=options.true_actions,
        true_detections=options.true_detections,
        true_rewards=options.true_rewards,
        gamma=options.gamma,
    )
    pseudo, pseudo_videos = (
        _pseudo_actions(run, inputs) if inputs.active is not None else (None,) * 2
    )
    labels_info: dict[str, Any] = {"config": _jsonable(asdict(label_cfg))}
    parts = []
    if inputs.tours is not None:
        from_tours = build_transitions(inputs.tours, pseudo, label_cfg)
        labels_info["report"] = label_report(from_tours, inputs.tours)
        parts.append((from_tours, 0))
        v = int(inputs.tours.manifest["views"])
        for k in range(len(inputs.twin_features)):
            offset = inputs.twin_offset(k)
            parts.append((twin_transitions(from_tours, v, options.views, offset), 0))
    if inputs.videos is not None:
        video_cfg = LabelConfig(gamma=options.gamma, views=(0,))
        from_videos = build_transitions(inputs.videos, pseudo_videos, video_cfg)
        labels_info["videos_report"] = label_report(from_videos, inputs.videos)
        labels_info["videos_reward_rule"] = inputs.videos.manifest["detections"]
        parts.append((from_videos, inputs.tour_rows()))
    transitions = concat_transitions(parts)
    if options.video_share is not None:
        first, second = len(parts[0][0]), len(parts[1][0])
        transitions = transitions.subset(mix_index(first, second, options.video_share))
        labels_info["video_share"] = options.video_share
    return transitions, options.returns, labels_info


def _pseudo_actions(run: _Run, inputs: _Inputs) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Stage 2: the inverse model (cached in the work folder, else trained on the active
    frames; its report into report["inverse"]) and its pseudo-actions for the tours and the
    videos (None for a source not given)."""
    from sim_runner.learning.labels.inverse_model import (
        InverseConfig,
        fit_warning,
        load_inverse,
        predict_actions,
        save_inverse,
        train_inverse,
    )

    options = run.options
    inv_name = f"inverse-{inputs.fingerprint}-s{options.seed}-e{options.inverse_epochs}"
    inv_name += f"-lr{options.inverse_lr:g}"
    if options.active_codec is not None:
        inv_name += f"-{options.active_codec.tag}"
    inv_path = run.work / f"{inv_name}.pt"
    with run.timed("inverse_s"):
        if inv_path.is_file():
            inverse, _, inv_report = load_inverse(inv_path)
        else:
            inv_cfg = InverseConfig(
                seed=options.seed, epochs=options.inverse_epochs, lr=options.inverse_lr
            )
            inverse, inv_report = train_inverse(inputs.active_features, inputs.active, inv_cfg)
            save_inverse(inv_path, inverse, inv_cfg, inv_report)
    run.report["inverse"] = {
        **inv_report,
        "active_codec": None if options.active_codec is None else asdict(options.active_codec),
    }
    print(f"inverse model: held-out accuracy {inv_report.get('heldout_accuracy')}")
    warning = fit_warning(inv_report)
    if warning is not None:
        run.report["inverse"]["warning"] = warning
        print(f"warning: {warning}", file=sys.stderr)
    tours = videos = None
    if inputs.tours is not None:
        tours = predict_actions(inverse, inputs.features, inputs.tours)
    if inputs.videos is not None:
        videos = predict_actions(inverse, inputs.video_features, inputs.videos, views=(0,))
    return tours, videos


def _fit_head(
    run: _Run, net: QNetwork, table: torch.Tensor, data: Any, mode: str
) -> tuple[QTrainer, list[dict[str, float]]]:
    """Stage 4: Q-learning (or regression) of the head on the feature table, resumable from
    out/trainer.pt; the learning curve as PNG and CSV. Returns (trainer, history)."""
    options = run.options
    out: Path = options.out
    # The run's gamma, lr, batch size, steps, target sync, seed and checkpoint interval.
    config = options_from(
        QConfig, options, mode=mode, log_every=max(1, min(options.log_every, options.steps))
    )
    trainer = QTrainer(HeadOnly(net), table, data, config, params=head_parameters(net))
    state_path = out / "trainer.pt"
    if options.resume and state_path.is_file():
        trainer.load(state_path)
        print(f"resumed at step {trainer.state.step}", file=sys.stderr)
    with run.timed("q_learning_s"):
        history = trainer.fit(progress=True, checkpoint=state_path)
    plot_learning_curve(history, out / "learning_curve.png", f"{options.supervision}: {mode}")
    write_csv(out / "learning_curve.csv", history)
    return trainer, history


def _training_metadata(
    run: _Run, inputs: _Inputs, trainer: QTrainer, data: Any, labels_info: dict[str, Any]
) -> dict[str, Any]:
    """Stage 5: the checkpoint's training record (how to reproduce it, what it saw)."""
    tours, spec, report = inputs.tours, inputs.spec, run.report
    return {
        "pipeline": "sim_runner.learning.training.pipeline",
        "supervision": run.options.supervision,
        "mode": trainer.config.mode,
        "q_config": trainer.config.to_dict(),
        "trunk": {**spec_dict(spec), "fingerprint": inputs.fingerprint, "frozen": True}
        | weights_record(spec.weights),
        "tours": None
        if tours is None
        else {k: tours.manifest.get(k) for k in ("split", "seed", "tours", "steps", "views")},
        "videos": None if inputs.videos is None else video_sources(inputs.videos),
        "twins": report.get("twins"),
        "transitions": int(len(data["before"]) if isinstance(data, dict) else len(data.before)),
        "labels": labels_info.get("config"),
        "inverse_heldout_accuracy": report.get("inverse", {}).get("heldout_accuracy"),
        "steps": trainer.state.step,
        "wall_s": round(run.timings["total_s"], 1),
        "commit": git_commit(),
        "command": report["command"],
        "host": f"{platform.machine()} {platform.processor() or platform.system()}",
        "torch": torch.__version__,
    }


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=str))
