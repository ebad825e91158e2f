"""The whole value-learning pipeline on a tiny configuration: tours -> features -> inverse
model -> pseudo-labels -> Q-learning -> a checkpoint the server loads (issue 5: "a tiny
configuration trains in CI in under a minute and its loss falls")."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from service.model import load_checkpoint
from sim_runner.commands import build_parser
from sim_runner.commands.train import train_options
from sim_runner.learning.tours.walker import generate_tours
from sim_runner.nav_env import SimCamera

CAMERA = SimCamera(width=32, height=32)


@pytest.fixture(scope="module")
def datasets(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("tours")
    common = dict(houses=2, tours_per_house=2, max_steps=24, camera=CAMERA, progress=False)
    generate_tours(root / "video", split="video", **common)
    generate_tours(root / "active", split="train", random_action_prob=0.5, **common)
    return root / "video", root / "active"


def _train(tours: Path, active: Path, out: Path, *extra: str) -> dict:
    from sim_runner.learning.training.pipeline import train

    # One cache of features and inverse model for every run of the module (as a user's reruns).
    work = tours.parent / "work"
    argv = ["train", "--tours", str(tours), "--active", str(active), "--out", str(out)]
    argv += ["--work", str(work), "--input-size", "32", "--bn-images", "64"]
    argv += ["--inverse-epochs", "2", "--steps", "400", "--batch-size", "16", "--lr", "1e-3"]
    argv += ["--target-sync", "100", "--log-every", "50", "--checkpoint-every", "200"]
    args = build_parser().parse_args([*argv, "--threads", "1", "--semantic-checks", "0", *extra])
    return train(train_options(args))


@pytest.fixture(scope="module")
def trained(datasets: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("train") / "vlv"
    _train(*datasets, out)
    return out


def test_pipeline_writes_a_trained_checkpoint_the_server_can_load(trained: Path) -> None:
    model, meta = load_checkpoint(trained / "vlv-qnet.pt")
    assert meta.trained is True
    assert meta.input_size == (32, 32)
    t = meta.training
    assert t["supervision"] == "vlv" and t["mode"] == "double_dqn"
    assert t["steps"] == 400
    assert t["q_config"]["gamma"] == 0.99 and t["q_config"]["batch_size"] == 16
    assert t["trunk"]["frozen"] is True and len(t["trunk"]["fingerprint"]) == 16
    assert t["transitions"] > 0
    # float16 on disk, float32 after loading; the network runs.
    raw = torch.load(trained / "vlv-qnet.pt", weights_only=True)
    assert raw["state_dict"]["fc3.weight"].dtype == torch.float16
    q = model(torch.zeros(2, 3, 32, 32))
    assert q.shape == (2, 5, 3) and q.dtype == torch.float32


def test_pipeline_loss_falls_and_reports(trained: Path) -> None:
    report = json.loads((trained / "report.json").read_text())
    inverse = report["inverse"]
    # Held-out pairs exist, and the accuracy is the share of them on the confusion's diagonal.
    confusion = np.array(inverse["confusion"])
    assert confusion.sum() == inverse["pairs"]["heldout"] > 0
    assert confusion.sum(axis=1).tolist() == inverse["action_counts"]["heldout"]
    assert inverse["heldout_accuracy"] == pytest.approx(np.trace(confusion) / confusion.sum())
    # The pseudo-actions are the inverse model's, not the recorded ones: they disagree somewhere.
    assert 0.0 < report["labels"]["report"]["action_agreement"] < 1.0
    assert report["labels"]["config"]["true_actions"] is False
    rows = [line.split(",") for line in (trained / "learning_curve.csv").read_text().split()]
    head, body = rows[0], np.array(rows[1:], dtype=float)
    loss = body[:, head.index("loss")]
    assert len(loss) == 8
    assert loss[-2:].mean() < loss[:2].mean()
    assert (trained / "learning_curve.png").stat().st_size > 1000


def test_training_is_deterministic_and_resumable(
    datasets: tuple[Path, Path], trained: Path, tmp_path: Path
) -> None:
    again = tmp_path / "again"
    _train(*datasets, again)
    a, _ = load_checkpoint(trained / "vlv-qnet.pt")
    b, _ = load_checkpoint(again / "vlv-qnet.pt")
    for (name, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
        assert torch.equal(x, y), name
    # Resume: 400 more steps continue the saved trainer (its step counter carries on).
    _train(*datasets, again, "--resume", "--steps", "600")
    _, meta = load_checkpoint(again / "vlv-qnet.pt")
    assert meta.training["steps"] == 600


def test_strong_supervision_regresses_the_geodesic_values(
    datasets: tuple[Path, Path], tmp_path: Path
) -> None:
    out = tmp_path / "strong"
    _train(*datasets, out, "--supervision", "strong")
    _, meta = load_checkpoint(out / "vlv-qnet.pt")
    assert meta.training["supervision"] == "strong" and meta.training["mode"] == "regress"
    report = json.loads((out / "report.json").read_text())
    assert "inverse" not in report  # no pseudo-labels are needed
    assert report["final"]["loss"] < 0.5


def test_returns_picks_what_the_head_learns(
    datasets: tuple[Path, Path], trained: Path, tmp_path: Path
) -> None:
    """--returns mc, td0 and nstep train on the same transitions with their own targets: the
    mode is recorded and the heads differ from double DQN's and from each other; strong
    supervision refuses the option, and --n-step belongs to nstep."""
    heads = {"double_dqn": load_checkpoint(trained / "vlv-qnet.pt")[0].state_dict()}
    modes = {"mc": (), "td0": (), "nstep": ("--n-step", "5")}
    for mode, extra in modes.items():
        out = tmp_path / mode
        _train(*datasets, out, "--returns", mode, *extra)
        model, meta = load_checkpoint(out / "vlv-qnet.pt")
        assert meta.training["mode"] == mode and meta.training["supervision"] == "vlv"
        heads[mode] = model.state_dict()
    assert meta.training["q_config"]["n_step"] == 5
    for mode in modes:
        assert not torch.equal(heads[mode]["fc3.weight"], heads["double_dqn"]["fc3.weight"])
    assert not torch.equal(heads["nstep"]["fc3.weight"], heads["td0"]["fc3.weight"])
    assert not torch.equal(heads["nstep"]["fc3.weight"], heads["mc"]["fc3.weight"])
    with pytest.raises(SystemExit, match="--returns is for Q-learning"):
        _train(*datasets, tmp_path / "refused", "--supervision", "strong", "--returns", "mc")
    for given in ("4", "8"):  # the default's value given is refused as well
        with pytest.raises(SystemExit, match="--n-step is for --returns nstep"):
            _train(*datasets, tmp_path / "refused", "--n-step", given)


def test_true_actions_ablation_skips_the_inverse_model(
    datasets: tuple[Path, Path], tmp_path: Path
) -> None:
    out = tmp_path / "true-actions"
    _train(datasets[0], datasets[1], out, "--true-actions", "--true-rewards")
    report = json.loads((out / "report.json").read_text())
    assert "inverse" not in report
    assert report["labels"]["config"]["true_actions"] is True
    assert report["labels"]["config"]["true_rewards"] is True
    # The labels are the ground truth: the recorded actions and the geodesic rewards.
    labels = report["labels"]["report"]
    assert labels["transitions"] > 0 and labels["action_agreement"] == 1.0
    assert labels["reward_rate"] == labels["true_reward_rate"]
    rewarded = [c for c, rate in labels["true_reward_rate"].items() if rate]
    assert rewarded, labels["true_reward_rate"]  # some class is close on some tour
    for c in rewarded:
        assert labels["precision"][c] == labels["recall"][c] == 1.0, c


def test_training_reports_the_semantic_checks_of_its_model(
    datasets: tuple[Path, Path], tmp_path: Path
) -> None:
    """--semantic-checks HOUSES: the report holds the checks of the checkpoint just written,
    the same summary as the files in OUT/semantic-checks/ (views of val houses of the tours'
    world)."""
    out = tmp_path / "checked"
    report = _train(*datasets, out, "--steps", "40", "--semantic-checks", "1")
    checks = report["semantic_checks"]
    assert checks["settings"]["houses"] == 1 and checks["settings"]["world"] == "classic"
    assert checks["settings"]["split"] == "val"
    assert checks["checkpoint"] == str(out / "vlv-qnet.pt") and checks["trained"] is True
    assert checks["verdict"].startswith(("object effect", "no qualifying view"))
    written = json.loads((out / "semantic-checks" / "semantic-checks.json").read_text())
    assert written["overall"] == checks["overall"] and written["verdict"] == checks["verdict"]
    assert report["timings_s"]["semantic_checks_s"] > 0


def test_the_checks_after_training_use_the_tours_world(tmp_path: Path) -> None:
    from sim_runner.learning.tours.data import load_tours
    from sim_runner.learning.training.checks import check_world

    small = dict(houses=1, tours_per_house=1, max_steps=4, camera=CAMERA, progress=False)
    generate_tours(tmp_path / "c", split="video", house_world="contents", **small)
    generate_tours(tmp_path / "n", split="video", look_noise=0.5, **small)
    assert check_world(load_tours(tmp_path / "c")) == ("contents", 0.0)
    assert check_world(load_tours(tmp_path / "n")) == ("classic", 0.5)
