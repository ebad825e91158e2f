"""The bf16 and INT8 runtimes, the decision check and ``VLV_RUNTIME=auto``."""

from __future__ import annotations

import json
import time
from dataclasses import replace

import numpy as np
import onnx
import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.config import Settings
from service.inference.runtimes import auto
from service.inference.runtimes.agreement import (
    DEFAULT_PANORAMAS,
    Agreement,
    PanoramaFileError,
    agreement,
    load_panoramas,
)
from service.inference.runtimes.build import make_runtime
from service.inference.runtimes.cpu import CpuInfo, parse_cpuinfo
from service.inference.runtimes.decisions import DecisionAgreement, Situations, load_situations
from service.inference.runtimes.int8 import RANGE_PANORAMAS, Int8Runtime, quantize
from service.inference.runtimes.navigation import NavigationRecord
from service.inference.runtimes.onnx_cpu import export_onnx
from service.inference.runtimes.torch_cpu import Bf16Runtime
from service.model import untrained_model
from service.model.preprocess import preprocess

SMALL = (64, 64)

CPUINFO = """processor\t: 0
model name\t: Intel(R) Xeon(R) Platinum 8480+
flags\t\t: fpu sse2 avx2 avx512f avx512_vnni avx512_bf16 amx_bf16 amx_tile
processor\t: 1
model name\t: ignored second processor
"""


@pytest.fixture(scope="module")
def small():
    return untrained_model(SMALL)


@pytest.fixture(scope="module")
def panoramas() -> np.ndarray:
    return load_panoramas()


@pytest.fixture(scope="module")
def situations() -> Situations:
    whole = load_situations()
    # A few sessions keep the test quick: the first four, with their panoramas renumbered.
    return _first_sessions(whole, 4)


def _first_sessions(whole: Situations, count: int) -> Situations:
    episodes = whole.episodes[:count]
    used = sorted({c.panorama for e in episodes for c in e.calls if c.panorama >= 0})
    index = {old: new for new, old in enumerate(used)}
    renumbered = tuple(
        replace(e, calls=tuple(replace(c, panorama=index.get(c.panorama, -1)) for c in e.calls))
        for e in episodes
    )
    return Situations(whole.panoramas[used], renumbered, whole.source)


def _images(panoramas: np.ndarray, count: int) -> np.ndarray:
    return panoramas[:count].reshape(-1, *panoramas.shape[2:])


def test_cpuinfo_flags_decide_bf16_and_vnni():
    amx = parse_cpuinfo(CPUINFO)
    assert amx.name == "Intel(R) Xeon(R) Platinum 8480+"
    assert amx.native_bf16 and amx.vnni
    assert amx.summary()["flags"] == ["avx2", "avx512f", "avx512_vnni", "amx_bf16", "avx512_bf16"]
    epyc = parse_cpuinfo("model name : AMD EPYC 7B13\nflags : fpu sse2 avx2 fma\n")
    assert not epyc.native_bf16 and not epyc.vnni and epyc.summary()["flags"] == ["avx2"]
    assert not CpuInfo("unknown", frozenset()).native_bf16


def test_agreement_counts_value_gaps_and_best_directions():
    rng = np.random.default_rng(0)
    ref = rng.uniform(0, 1, (10, 12, 5))
    same = agreement(ref, ref.copy())
    assert same == Agreement(panoramas=10, max_abs_diff=0.0, best_agreement=1.0) and same.passes()
    moved = ref.copy()
    best = ref[0, :, 2].argmax()
    moved[0, best, 2] -= 2.0  # panorama 0's best direction for class 2 is now another one
    a = agreement(ref, moved)
    assert a.max_abs_diff == pytest.approx(2.0)
    assert a.best_agreement == pytest.approx(1 - 1 / 50)
    assert not a.passes()
    small_noise = agreement(ref, ref + 0.01)  # a shift changes no ranking and stays in tolerance
    assert small_noise.passes() and small_noise.best_agreement == 1.0
    with pytest.raises(ValueError, match=r"two \(P, D, C\) arrays"):
        agreement(ref, ref[:5])


def test_the_shipped_panoramas_load_and_a_wrong_file_is_refused(tmp_path, panoramas):
    assert panoramas.dtype == np.uint8 and panoramas.shape[1:] == (12, 128, 128, 3)
    assert len(panoramas) > RANGE_PANORAMAS  # some to calibrate on, the rest to check
    np.savez(tmp_path / "other.npz", panoramas=panoramas[:1], manifest=json.dumps({"format": "x"}))
    with pytest.raises(PanoramaFileError, match="format 'x'"):
        load_panoramas(tmp_path / "other.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(PanoramaFileError, match="not a runtime panoramas file"):
        load_panoramas(tmp_path / "junk.npz")
    assert DEFAULT_PANORAMAS.is_file()


@pytest.mark.parametrize("mode", ["weights", "autocast"])
def test_bf16_runtime_is_close_to_fp32(small, mode):
    model, metadata = small
    x = np.random.default_rng(1).standard_normal((6, 3, *SMALL)).astype(np.float32)
    ref = make_runtime("torch", model, metadata).predict(x)
    bf16 = Bf16Runtime(model, metadata, mode=mode)
    q = bf16.predict(x)
    assert bf16.name == "bf16" and q.dtype == np.float32 and q.shape == ref.shape
    err = np.abs(q - ref).max()
    assert 0 < err < 0.05 * np.abs(ref).max()  # bf16 rounds (err > 0), but only by ~1%
    with pytest.raises(ValueError, match="unknown bf16 mode 'fp8'"):
        Bf16Runtime(model, metadata, mode="fp8")


def test_int8_quantizes_the_trunk_but_its_first_conv(small, panoramas):
    model, metadata = small
    calibration = preprocess(list(_images(panoramas, 2)), SMALL, metadata.mean, metadata.std)
    graph = onnx.load_from_string(quantize(export_onnx(model, SMALL), calibration, True))
    ops = [n.op_type for n in graph.graph.node]
    assert ops.count("QLinearConv") == 19  # 20 trunk convs (3 of them downsampling) but conv1
    assert ops.count("Conv") == 2  # the first one and the head's
    assert ops.count("Gemm") == 3
    with pytest.raises(ValueError, match="at least one image"):
        quantize(export_onnx(model, SMALL), calibration[:0], True)


def test_int8_runtime_scores_near_fp32(small, panoramas):
    model, metadata = small
    runtime = Int8Runtime(model, metadata, range_images=_images(panoramas, 2))
    x = preprocess(list(_images(panoramas[4:], 1)), SMALL, metadata.mean, metadata.std)
    ref = make_runtime("torch", model, metadata).predict(x)
    q = runtime.predict(x)
    assert runtime.name == "int8" and q.shape == (12, 5, 3) and q.dtype == np.float32
    assert 0 < np.abs(q - ref).max() < 0.25 * np.abs(ref).max()
    assert runtime.predict(x[:0]).shape == (0, 5, 3)


def _decisions(same: float, ranking: float = 1.0) -> DecisionAgreement:
    return DecisionAgreement(
        situations=40, same_decision=same, ranking=ranking, relative_change_p95=0.1
    )


def test_choose_takes_the_fastest_that_decides_as_fp32_and_prefers_exact_on_near_ties():
    ok = Agreement(panoramas=4, max_abs_diff=0.0, best_agreement=1.0)
    off = Agreement(panoramas=4, max_abs_diff=0.3, best_agreement=0.6)
    candidates = [
        auto.Candidate("torch", 100.0, ok, decisions=_decisions(1.0)),
        auto.Candidate("onnx", 130.0, ok, decisions=_decisions(1.0)),
        auto.Candidate("bf16", skipped="emulated on this CPU"),
        auto.Candidate("int8", 300.0, off, decisions=_decisions(0.90, 0.7)),
    ]
    name, reason = auto._choose(candidates)
    assert name == "onnx"
    assert "int8 300 img/s but decides otherwise (same decision 90%, ranking kept 70%)" in reason
    assert "bf16 not tried (emulated on this CPU)" in reason
    candidates[0] = replace(candidates[0], images_per_s=126.0)  # within 5% of onnx: torch serves
    name, reason = auto._choose(candidates)
    assert name == "torch" and "near the fastest, more exact" in reason
    # Values far from fp32's do not matter where the decisions are fp32's: int8 serves.
    candidates[3] = replace(candidates[3], decisions=_decisions(0.96, 0.95))
    name, reason = auto._choose(candidates)
    assert name == "int8" and "navigation not validated on this CPU kind" in reason
    # ... unless its recorded navigation check failed on this CPU kind.
    assert not replace(candidates[3], navigation="failed").passed
    # Below either share it does not serve.
    assert not replace(candidates[3], decisions=_decisions(0.94, 1.0)).passed
    assert not replace(candidates[3], decisions=_decisions(1.0, 0.94)).passed
    # Without situations only the exact runtimes serve.
    assert auto.Candidate("onnx", 1.0).passed and not auto.Candidate("bf16", 1.0).passed


class NoisyRuntime:
    """A test double of a low-precision runtime: a real one's output plus fixed noise."""

    def __init__(self, inner, noise: float) -> None:
        self.inner, self.noise, self.calls = inner, noise, 0
        self.name, self.metadata = "noisy", inner.metadata

    def predict(self, batch: np.ndarray) -> np.ndarray:
        self.calls += 1
        q = self.inner.predict(batch)
        rng = np.random.default_rng(self.calls)
        return q + rng.uniform(-self.noise, self.noise, q.shape).astype(np.float32)


def test_the_check_scores_the_situations_against_the_torch_reference(small, situations):
    model, metadata = small
    torch_rt = make_runtime("torch", model, metadata)
    checker = auto._Checker(situations, metadata)
    with pytest.raises(RuntimeError, match="torch reference must be checked first"):
        checker.check(NoisyRuntime(torch_rt, noise=0.0))
    values_check, reference = checker.check(torch_rt)
    assert values_check.max_abs_diff == 0.0 and values_check.panoramas == len(situations.panoramas)
    assert reference.same_decision == 1.0 and reference.situations == situations.count
    noisy = NoisyRuntime(torch_rt, noise=1.0)
    values_noisy, decisions_noisy = checker.check(noisy)
    assert values_noisy.max_abs_diff > 0.5 and not decisions_noisy.passes()
    assert noisy.calls == -(-len(situations.panoramas) // auto.CHUNK)
    quiet = NoisyRuntime(torch_rt, noise=1e-7)
    values_quiet, decisions_quiet = checker.check(quiet)
    assert decisions_quiet.passes() and 0 < values_quiet.max_abs_diff < 1e-6


def test_select_runtime_serves_a_runtime_that_decides_as_fp32(
    small, panoramas, situations, monkeypatch
):
    model, metadata = small
    # Claim native bf16, so that every runtime is tried (on a CPU without it bf16 is emulated,
    # slow but correct).
    amx = parse_cpuinfo(CPUINFO)
    monkeypatch.setattr(auto, "cpu_info", lambda: amx)
    runtime, selection = auto.select_runtime(
        model, metadata, panoramas=panoramas, situations=situations, timing_s=0.05
    )
    report = selection.to_dict()
    names = [c["name"] for c in report["candidates"]]
    assert names == ["torch", "onnx", "bf16", "int8"]
    assert all(c["skipped"] is None for c in report["candidates"])
    chosen = next(c for c in report["candidates"] if c["name"] == selection.chosen)
    assert chosen["passed"] and runtime.name == selection.chosen
    fastest_passing = max(c["images_per_s"] for c in report["candidates"] if c["passed"])
    assert chosen["images_per_s"] * auto.TIE_MARGIN >= fastest_passing
    acceptance = report["acceptance"]
    assert acceptance["same_decision"] == 0.95 and acceptance["ranking"] == 0.95
    assert acceptance["relative_tolerance"] == 0.25
    assert acceptance["situations"] == situations.count > 10
    assert selection.chosen in selection.reason
    assert chosen["decisions"]["same_decision"] >= 0.95 and chosen["decisions"]["ranking"] >= 0.95
    assert all(c["navigation"] == "not validated" for c in report["candidates"])
    assert report["cpu"]["kind"] == "amx"


def test_without_situations_only_fp32_runtimes_compete(small, monkeypatch, tmp_path):
    model, metadata = small
    monkeypatch.setattr(auto, "DEFAULT_SITUATIONS", tmp_path / "absent.npz")
    runtime, selection = auto.select_runtime(model, metadata, timing_s=0.05)
    skipped = {c.name: c.skipped for c in selection.candidates}
    assert skipped["int8"] == "no decision situations to check it on"
    assert runtime.name in ("torch", "onnx") and selection.situations == 0


def test_a_runtime_whose_navigation_check_failed_here_is_not_tried(small, situations, monkeypatch):
    model, metadata = small
    amx = parse_cpuinfo(CPUINFO)
    monkeypatch.setattr(auto, "cpu_info", lambda: amx)
    lost = NavigationRecord("bf16", "amx", "Xeon", 200, -0.03, (-0.06, -0.002), "eval ...")
    elsewhere = NavigationRecord("int8", "avx2", "EPYC", 200, -0.05, (-0.08, -0.02))
    _, selection = auto.select_runtime(
        model, metadata, situations=situations, records=[lost, elsewhere], timing_s=0.05
    )
    by_name = {c.name: c for c in selection.candidates}
    assert by_name["bf16"].navigation == "failed" and not by_name["bf16"].passed
    assert "its navigation check failed on this CPU kind (SPL -0.030" in by_name["bf16"].skipped
    assert by_name["int8"].navigation == "not validated"  # its record is of another CPU kind
    assert by_name["int8"].skipped is None and by_name["int8"].decisions is not None
    assert selection.chosen != "bf16"


def test_v1_model_reports_the_auto_selection():
    settings = Settings(untrained=True, untrained_input_size=32, torch_threads=1, runtime="auto")
    with TestClient(create_app(settings)) as c:
        deadline = time.monotonic() + 120
        while c.get("/readyz").status_code != 200:
            assert time.monotonic() < deadline, "the model did not load"
            time.sleep(0.05)
        info = c.get("/v1/model").json()
    selection = info["runtime_selection"]
    assert info["runtime"] == selection["chosen"]
    assert {c["name"] for c in selection["candidates"]} == {"torch", "onnx", "bf16", "int8"}
    assert selection["cpu"]["name"] and isinstance(selection["cpu"]["native_bf16"], bool)
    with TestClient(create_app(Settings(untrained=True, untrained_input_size=32))) as c:
        deadline = time.monotonic() + 60
        while c.get("/readyz").status_code != 200:
            assert time.monotonic() < deadline, "the model did not load"
            time.sleep(0.05)
        named = c.get("/v1/model").json()
    assert named["runtime"] == "torch" and named["runtime_selection"] is None
