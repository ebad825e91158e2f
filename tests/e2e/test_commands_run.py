"""Commands no other test runs, each once on tiny inputs, their output read back by the code
that consumes it: `episodes` by `eval --episodes-file`, `calibrate`'s stop distances by the
server's reader, `runtime-panoramas` by the server's runtime check, `runtime-situations` by
the decision check, `probe`'s JSON by its statistics. In-process (sim_runner.commands.main),
against the session's real server."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from service.inference.runtimes.agreement import load_panoramas
from service.inference.runtimes.decisions import decision_agreement, load_situations
from service.policy.calibration import read_stop_distances, served_stop_distances
from sim_runner.commands import main
from sim_runner.episodes import load_episodes
from sim_runner.report import read_jsonl

pytestmark = pytest.mark.e2e
TINY = ["--resolution", "48", "--max-steps", "30"]


def test_episodes_written_are_the_episodes_eval_runs(base_url: str, tmp_path: Path) -> None:
    path = tmp_path / "eps.json.gz"
    assert main(["episodes", "--split", "test", "--episodes", "2", "--out", str(path)]) == 0
    episodes, meta = load_episodes(path)
    assert len(episodes) == 2 and meta["split"] == "test"
    out = tmp_path / "run"
    argv = ["eval", "--server", base_url, "--episodes-file", str(path), "--method", "vlv"]
    assert main([*argv, *TINY, "--out", str(out)]) == 0
    records = read_jsonl(out / "episodes.jsonl")
    assert [r.episode_id for r in records] == [e.episode_id for e in episodes]
    assert [r.category for r in records] == [e.category for e in episodes]


def test_calibrate_writes_stop_distances_the_server_reads(base_url: str, tmp_path: Path) -> None:
    write = tmp_path / "stop_distances.json"
    write.write_text(json.dumps({"detection_seeker": {"bed": 0.5}}))  # merged, not replaced
    argv = ["calibrate", "--server", base_url, "--episodes", "1", "--method", "vlv"]
    argv += ["--resolution", "48"]  # calibrate runs its episodes to the end: no --max-steps
    assert main([*argv, "--write", str(write), "--out", str(tmp_path / "run")]) == 0
    served = served_stop_distances(None, override=write)  # what VLV_STOP_DISTANCES loads
    assert served.table == read_stop_distances(write).table
    assert served.table["detection_seeker"] == {"bed": 0.5}
    table = json.loads((tmp_path / "run" / "calibration.json").read_text())
    records = read_jsonl(tmp_path / "run" / "episodes.jsonl")
    assert {r.category for r in records} == set(table) == set(served.table["vlv"])
    for category, row in table.items():
        assert served.for_session("vlv", category) == row["d_c"], category
        assert row["n"] == sum(r.category == category for r in records)
        assert all(r.stop == "none" for r in records)  # run without stopping, then replayed


def test_runtime_panoramas_load_in_the_servers_check(tmp_path: Path) -> None:
    out = tmp_path / "panoramas.npz"
    argv = ["runtime-panoramas", "--split", "val", "--panoramas", "3", "--houses", "2"]
    assert main([*argv, "--resolution", "32", "--out", str(out)]) == 0
    panoramas = load_panoramas(out)
    assert panoramas.shape[0] == 3 and panoramas.shape[-3:] == (32, 32, 3)
    assert panoramas.dtype == np.uint8 and panoramas.std() > 0  # rendered, not blank


def test_runtime_situations_replay_in_the_servers_decision_check(tmp_path: Path) -> None:
    out = tmp_path / "situations.npz"
    argv = ["runtime-situations", "--split", "val", "--episodes", "2", "--max-calls", "2"]
    assert main([*argv, "--resolution", "32", "--out", str(out)]) == 0
    situations = load_situations(out)
    assert len(situations.episodes) == 2 and 2 <= situations.count <= 4
    assert situations.panoramas.shape[1:] == (12, 32, 32, 3) and situations.panoramas.std() > 0
    assert all(
        e.calls[0].panorama >= 0 and e.calls[0].grid is not None for e in situations.episodes
    )
    classes = ("bed", "chair", "couch", "dining_table", "toilet")
    ref = np.random.default_rng(0).uniform(size=(len(situations.panoramas), 12, len(classes)))
    same = decision_agreement(situations, classes, ref, ref)
    assert same.situations == situations.count and same.same_decision == 1.0


def test_probe_writes_its_statistics(tmp_path: Path) -> None:
    out = tmp_path / "probe.json"
    argv = ["probe", "--untrained", "--split", "test", "--houses", "1"]
    assert main([*argv, "--points-per-house", "2", "--resolution", "32", "--json", str(out)]) == 0
    stats = json.loads(out.read_text())
    assert (stats["split"], stats["houses"], stats["points"]) == ("test", 1, 2)
    assert stats["checkpoint"] == "untrained" and stats["trained"] is False
    assert -1.0 <= stats["spearman"] <= 1.0 and 0.0 <= stats["top1_good"] <= 1.0
    counted = [v["n"] for v in stats["by_category"].values() if v["n"]]
    assert counted and all(n == 2 for n in counted)  # every class present, at each point
    assert not any(isinstance(v, float) and math.isnan(v) for v in stats.values())
