"""``python -m sim_runner train``: the value function from tours or videos, end to end
(sim_runner.learning.training.pipeline: the trunk's features, the inverse model, pseudo-labels,
Q-learning, the checkpoint).

    python -m sim_runner tours --out data/tours
    python -m sim_runner tours --split train --random-action-prob 0.5 --out data/active
    python -m sim_runner train --tours data/tours --active data/active --out data/train-vlv
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sim_runner.commands.common import option_group, positive_int
from sim_runner.options import options_from

if TYPE_CHECKING:
    from sim_runner.learning.training.pipeline import TrainOptions

NAME = "train"
HELP = "learn the value function from tours or videos"
DESCRIPTION = (
    "Learn the value function from tours or walkthrough videos, end to end: the trunk's "
    "features, the inverse model, pseudo-labels, Q-learning; the checkpoint and its report "
    "go to --out."
)
EXAMPLES = (
    "python -m sim_runner train --tours data/tours --active data/active --out data/train-vlv",
    "python -m sim_runner train --videos data/videos --active data/active --out data/train-videos",
)
REQUIRES = ("torch",)
#: --supervision: vlv, Q-learning from the videos; strong, the strong-supervision baseline.
SUPERVISION = ("vlv", "strong")
#: --returns: the learning targets of vlv supervision (sim_runner.learning.training.qlearning).
RETURNS = ("double_dqn", "td0", "nstep", "mc")
#: --n-step's default: the steps of the tour before --returns nstep bootstraps.
N_STEP = 8


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``train`` command's options (TrainOptions' fields)."""
    p.add_argument("--tours", type=Path, help="rendered tours to learn from (`tours` writes them)")
    p.add_argument(
        "--videos",
        type=Path,
        help="walkthrough videos to learn from (a dataset `videos ingest` wrote); alone or "
        "beside --tours",
    )
    p.add_argument(
        "--video-share",
        type=float,
        help="with --tours and --videos: the videos' share of every batch, in (0, 1) "
        "(default: their share of the transitions)",
    )
    p.add_argument(
        "--active",
        type=Path,
        help="frames with their true actions, for the inverse model (tours --split train)",
    )
    p.add_argument(
        "--active-codec",
        type=_codec,
        metavar="CRF,CHROMA",
        help="train the inverse model on the active frames passed through H.264 at these "
        "settings, e.g. '18,yuv420p' (what a phone writes), so it labels compressed videos "
        "as it labels clean frames (needs the videos extra)",
    )
    p.add_argument(
        "--twins",
        type=Path,
        nargs="+",
        default=(),
        metavar="DIR",
        help="the --tours drawn again in other walls and floors (tours --world-control "
        "paint-swap with the tours' options; further sets with --paint-draw 1, 2, ...): every "
        "transition also learned from its twin's frames in each set, so the value cannot tell "
        "a house by its paint",
    )
    p.add_argument("--out", type=Path, required=True, help="output folder (checkpoint, report)")
    p.add_argument("--work", type=Path, help="cache of features/inverse (default OUT/work)")
    p.add_argument("--log-every", type=int, default=500, help="steps between progress lines")
    p.add_argument("--checkpoint-every", type=int, default=20_000, help="steps between checkpoints")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument(
        "--threads", type=int, default=1, help="torch threads when training (extraction: all)"
    )
    p.add_argument("--resume", action="store_true", help="continue OUT/trainer.pt")
    p.add_argument(
        "--semantic-checks",
        type=int,
        default=20,
        metavar="HOUSES",
        help="after training, the semantic checks on this many val houses (0: none); "
        "the report's semantic_checks and OUT/semantic-checks/",
    )

    _add_learning_options(p)


def _add_learning_options(p: argparse.ArgumentParser) -> None:
    """The networks' and their training's options, and the ablations, in their groups."""
    learning = option_group(p, "learning")
    learning.add_argument(
        "--supervision",
        choices=SUPERVISION,
        default="vlv",
        help="vlv: Q-learning from the videos; strong: regress the true distances (a baseline)",
    )
    learning.add_argument(
        "--views",
        type=_views,
        default=(0, 1, 2, 3),
        help="which of the tours' views make transitions, e.g. '0' for the front camera only "
        "(as a video has; default all four)",
    )
    learning.add_argument("--input-size", type=int, default=96, help="network input side (px)")
    learning.add_argument(
        "--trunk-weights", type=Path, help="a train-trunk file or torchvision's ResNet-18 weights"
    )
    learning.add_argument(
        "--object-head",
        action="store_true",
        help="the network also reads the trunk's per-cell chance of each class's object (the "
        "kind head that --trunk-weights, a train-trunk file, carries)",
    )
    learning.add_argument(
        "--cell-head",
        action="store_true",
        help="the network scores each cell of the trunk's grid and takes the best cell's score, "
        "so that one cell showing the object can carry the value (default: fully connected "
        "layers over the whole grid)",
    )
    learning.add_argument("--bn-images", type=int, default=4096, help="frames for BN statistics")
    learning.add_argument("--inverse-epochs", type=int, default=10, help="inverse model epochs")
    learning.add_argument(
        "--inverse-lr", type=float, default=1e-4, help="Adam lr of the inverse model"
    )
    learning.add_argument("--gamma", type=float, default=0.99, help="discount per step")
    learning.add_argument(
        "--returns",
        choices=RETURNS,
        default="double_dqn",
        help="what the head learns from the pseudo-labelled transitions: double_dqn, the "
        "paper's Q-learning; td0, the value of the tours' own driving, bootstrapped; nstep, "
        "the same over the tour's next --n-step steps, then bootstrapped; mc, the "
        "discounted return to the class's first reward along the tour (0 where none)",
    )
    learning.add_argument(
        "--n-step",
        type=positive_int,
        help=f"steps of the tour before --returns nstep bootstraps (1: td0; default {N_STEP})",
    )
    learning.add_argument(
        "--lr", type=float, default=1e-4, help="Adam learning rate of the Q-network"
    )
    learning.add_argument("--batch-size", type=int, default=16, help="transitions per step")
    learning.add_argument("--steps", type=int, default=300_000, help="Q-learning steps")
    learning.add_argument(
        "--target-sync", type=int, default=8000, help="steps between target-network copies"
    )
    ablations = option_group(p, "ablations")
    ablations.add_argument("--true-actions", action="store_true", help="the tours' actions")
    ablations.add_argument("--true-detections", action="store_true", help="noise-free scores")
    ablations.add_argument("--true-rewards", action="store_true", help="geodesic < 1 m")


def _codec(text: str) -> Any:
    from sim_runner.learning.videos.codec import parse_codec

    try:
        return parse_codec(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _views(text: str) -> tuple[int, ...]:
    try:
        views = tuple(int(v) for v in text.split(","))
    except ValueError:
        views = ()
    if not views or min(views) < 0 or max(views) > 3 or len(set(views)) != len(views):
        raise argparse.ArgumentTypeError(
            f"views are distinct numbers 0-3, e.g. '0,2'; got {text!r}"
        )
    return views


def run(args: argparse.Namespace) -> int:
    """Train; the checkpoint and the report go to --out."""
    from sim_runner.learning.training.pipeline import train

    train(train_options(args))
    return 0


def train_options(args: argparse.Namespace) -> TrainOptions:
    """The TrainOptions of the parsed options (each field is the option of its name)."""
    from sim_runner.learning.training.pipeline import TrainOptions

    if args.returns != "nstep" and args.n_step is not None:
        raise SystemExit("error: --n-step is for --returns nstep")
    if args.supervision != "vlv" and args.returns != "double_dqn":
        raise SystemExit("error: --returns is for Q-learning; --supervision strong regresses")
    if args.object_head and args.cell_head:
        raise SystemExit("error: --object-head and --cell-head are two heads; choose one")
    if args.object_head:
        _check_kind_head(args.trunk_weights)
    return options_from(TrainOptions, args, n_step=args.n_step or N_STEP, twins=tuple(args.twins))


def _check_kind_head(trunk_weights: Path | None) -> None:
    """SystemExit unless trunk_weights carries a kind head (that it names each class the
    tours name is checked when the network is made)."""
    from sim_runner.learning.perception.weights import TrunkWeightsError, read_kind_head

    if trunk_weights is None:
        raise SystemExit("error: --object-head needs --trunk-weights, a train-trunk file")
    try:
        read_kind_head(trunk_weights, ())
    except TrunkWeightsError as exc:
        raise SystemExit(f"error: --object-head: {exc}") from None
