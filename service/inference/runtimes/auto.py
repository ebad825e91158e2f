"""``VLV_RUNTIME=auto``: measure the runtimes this CPU can run, serve the fastest that agrees.

At start-up each candidate is built on the model and

1. checked against fp32 torch on the runtime panoramas (:mod:`.agreement`), a few panoramas at
   a time; a runtime stops being checked as soon as it exceeds the value tolerance (fp32 ONNX
   Runtime, exact by construction, on the first few only: enough to catch a broken export);
2. timed: images/s on one 12-image panorama, from the median of at least 4 calls (and
   ``timing_s`` seconds), one runtime at a time, twice (see ``_images_per_s``).

The fastest candidate that passes serves; where a more exact one is within ``TIE_MARGIN`` of
it, that one does (exactness order: ``names.RUNTIMES``, torch, onnx, bf16, int8). bf16 is a
candidate only where the CPU computes it natively (:mod:`.cpu`); ONNX Runtime's two only where
it is installed. What was measured and why the winner won is kept in a :class:`Selection`,
which the server logs and reports in ``/v1/model``. Each step is logged as it starts and ends
(the candidates, each build and its agreement, the timing and each speed), so a server that is
still selecting says what it is doing.
"""

from __future__ import annotations

import importlib.util
import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from service.inference.runtimes.agreement import (
    BEST_AGREEMENT,
    DEFAULT_PANORAMAS,
    VALUE_TOLERANCE,
    Agreement,
    PanoramaFileError,
    agreement,
    load_panoramas,
)
from service.inference.runtimes.base import ModelRuntime
from service.inference.runtimes.build import make_runtime
from service.inference.runtimes.cpu import cpu_info
from service.inference.runtimes.int8 import RANGE_PANORAMAS, Int8Runtime
from service.inference.runtimes.names import REFERENCE, RUNTIMES
from service.model.checkpoint import ModelMetadata
from service.model.preprocess import preprocess
from service.model.qnetwork import QNetwork, values

log = logging.getLogger("service")

#: Most exact first: of two runtimes near-equally fast, the earlier serves.
EXACTNESS = RUNTIMES
#: A more exact runtime this close to the fastest (ratio of images/s) serves instead.
TIE_MARGIN = 1.05
#: Calls timed per runtime, at least.
TIMED_CALLS = 4
#: Panoramas scored per agreement step (a failing runtime stops after the step that fails).
CHUNK = 4


@dataclass(frozen=True)
class Candidate:
    """One runtime as auto saw it: not tried (why), or its speed and agreement."""

    name: str
    images_per_s: float | None = None
    agreement: Agreement | None = None
    skipped: str | None = None

    @property
    def passed(self) -> bool:
        return self.skipped is None and self.agreement is not None and self.agreement.passes()

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "images_per_s": None if self.images_per_s is None else round(self.images_per_s, 1),
            "agreement": None if self.agreement is None else self.agreement.to_dict(),
            "passed": self.passed,
            "skipped": self.skipped,
        }


@dataclass(frozen=True)
class Selection:
    """Which runtime auto chose, why, and every candidate's figures."""

    chosen: str
    reason: str
    candidates: tuple[Candidate, ...] = ()
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "chosen": self.chosen,
            "reason": self.reason,
            "tolerance": {"max_abs_diff": VALUE_TOLERANCE, "best_agreement": BEST_AGREEMENT},
            "cpu": cpu_info().summary(),
            "seconds": round(self.seconds, 2),
            "candidates": [c.to_dict() for c in self.candidates],
        }


def candidate_names() -> list[tuple[str, str | None]]:
    """Every runtime with None, or with why auto does not try it on this machine."""
    has_ort = importlib.util.find_spec("onnxruntime") is not None
    has_onnx = importlib.util.find_spec("onnx") is not None
    cpu = cpu_info()
    why_not = {
        "torch": None,
        "onnx": None if has_ort else "onnxruntime is not installed",
        "bf16": None if cpu.native_bf16 else "emulated on this CPU (no amx_bf16, avx512_bf16)",
        "int8": None if has_ort and has_onnx else "onnxruntime or onnx is not installed",
    }
    return [(name, why_not[name]) for name in RUNTIMES]


def select_runtime(
    model: QNetwork,
    metadata: ModelMetadata,
    threads: int | None = None,
    panoramas: np.ndarray | None = None,
    timing_s: float = 0.2,
) -> tuple[ModelRuntime, Selection]:
    """The runtime auto serves for model, and the Selection that says why (module doc).

    panoramas: (N, 12, h, w, 3) uint8; None: the shipped runtime panoramas. Without any (the
    file is absent), only the exact fp32 runtimes compete, on speed alone.
    """
    t0 = time.perf_counter()
    if panoramas is None:
        try:
            panoramas = load_panoramas(DEFAULT_PANORAMAS)
        except PanoramaFileError as exc:
            log.warning("runtime auto: %s; only fp32 runtimes are considered", exc)
    check = range_images = None
    if panoramas is not None:
        range_images = panoramas[:RANGE_PANORAMAS]
        # Checked on panoramas INT8 did not measure its ranges on; on all of them if too few.
        many = len(panoramas) > RANGE_PANORAMAS
        check = panoramas[RANGE_PANORAMAS:] if many else panoramas

    checker = _Checker(check, metadata) if check is not None else None
    timing_batch = _timing_batch(check, metadata)
    built: dict[str, ModelRuntime] = {}
    agreements: dict[str, Agreement] = {}
    skipped: dict[str, str] = {}
    names = candidate_names()
    for name, why in names:
        if why is None and checker is None and name in ("bf16", "int8"):
            why = "no runtime panoramas to check it on"
        if why is not None:
            skipped[name] = why
    _log_candidates(names, skipped)
    for name, _ in names:
        if name in skipped:
            continue
        log.info("runtime auto: %s: building it and checking it against fp32", name)
        t_build = time.perf_counter()
        try:
            runtime = _build(name, model, metadata, threads, range_images)
        except Exception as exc:  # an optional runtime that cannot run here must not stop auto
            log.warning("runtime auto: %s failed to build: %s", name, exc)
            skipped[name] = f"failed to build: {exc}"
            continue
        built[name] = runtime
        if checker is not None:  # fp32 is exact by construction: one step catches a bad export
            agreements[name] = checker.check(runtime, steps=1 if name == "onnx" else None)
        else:  # fp32 runtimes need no check to agree with fp32
            agreements[name] = Agreement(panoramas=0, max_abs_diff=0.0, best_agreement=1.0)
        _log_agreement(name, agreements[name], time.perf_counter() - t_build)
    log.info("runtime auto: timing %s on one panorama", ", ".join(built))
    speeds = _images_per_s(built, timing_batch, timing_s)
    for name, speed in speeds.items():
        log.info("runtime auto: %s: %.0f images/s", name, speed)
    candidates = [
        Candidate(name, speeds.get(name), agreements.get(name), skipped.get(name))
        for name, _ in names
    ]
    chosen, reason = _choose(candidates)
    selection = Selection(chosen, reason, tuple(candidates), time.perf_counter() - t0)
    return built[chosen], selection


def _log_candidates(names: list[tuple[str, str | None]], skipped: dict[str, str]) -> None:
    tried = [name for name, _ in names if name not in skipped]
    log.info(
        "runtime auto: measuring %s on this CPU (%s)%s",
        ", ".join(tried),
        cpu_info().name or "unknown",
        "".join(f"; {name} not tried: {why}" for name, why in skipped.items()),
    )


def _log_agreement(name: str, result: Agreement, seconds: float) -> None:
    log.info(
        "runtime auto: %s: %s fp32 on %d panoramas (max diff %.4f, same best direction %.0f%%),"
        " %.1f s%s",
        name,
        "agrees with" if result.passes() else "disagrees with",
        result.panoramas,
        result.max_abs_diff,
        100 * result.best_agreement,
        seconds,
        " (it is the reference)" if name == REFERENCE else "",
    )


def _build(
    name: str,
    model: QNetwork,
    metadata: ModelMetadata,
    threads: int | None,
    range_images: np.ndarray | None,
) -> ModelRuntime:
    if name == "int8" and range_images is not None:
        images = range_images.reshape(-1, *range_images.shape[2:])
        return Int8Runtime(model, metadata, threads, images)
    return make_runtime(name, model, metadata, threads)


class _Checker:
    """Agreement with fp32 torch on the check panoramas, CHUNK panoramas at a time. The
    reference values of a chunk are computed when a runtime first needs them, and kept."""

    def __init__(self, panoramas: np.ndarray, metadata: ModelMetadata) -> None:
        self._panoramas = panoramas
        self._metadata = metadata
        self._reference: list[np.ndarray] = []
        self._reference_runtime: ModelRuntime | None = None

    def _batch(self, k: int) -> np.ndarray:
        m = self._metadata
        chunk = self._panoramas[k * CHUNK : (k + 1) * CHUNK]
        return preprocess(list(chunk.reshape(-1, *chunk.shape[2:])), m.input_size, m.mean, m.std)

    def _values(self, runtime: ModelRuntime, batch: np.ndarray) -> np.ndarray:
        directions = self._panoramas.shape[1]
        return values(runtime.predict(batch)).reshape(-1, directions, len(self._metadata.classes))

    def check(self, runtime: ModelRuntime, steps: int | None = None) -> Agreement:
        """Agreement on the panoramas (the first ``steps`` chunks of them, if given). fp32
        torch, the reference, is checked first and agrees with itself by definition."""
        if self._reference_runtime is None:
            if runtime.name != REFERENCE:
                raise RuntimeError(f"the {REFERENCE} reference must be checked first")
            self._reference_runtime = runtime
            return Agreement(len(self._panoramas), max_abs_diff=0.0, best_agreement=1.0)
        ref_seen, got_seen = [], []
        chunks = -(-len(self._panoramas) // CHUNK)
        for k in range(chunks if steps is None else min(steps, chunks)):
            batch = self._batch(k)
            if k == len(self._reference):
                self._reference.append(self._values(self._reference_runtime, batch))
            ref_seen.append(self._reference[k])
            got_seen.append(self._values(runtime, batch))
            result = agreement(np.concatenate(ref_seen), np.concatenate(got_seen))
            if result.max_abs_diff > VALUE_TOLERANCE:
                break  # failed whatever the rest would show
        return result


def _timing_batch(check: np.ndarray | None, metadata: ModelMetadata) -> np.ndarray:
    """One panorama's 12 views (random ones without panoramas), preprocessed."""
    m = metadata
    if check is None:
        rng = np.random.default_rng(0)
        return rng.standard_normal((12, 3, *m.input_size)).astype(np.float32)
    return preprocess(list(check[0]), m.input_size, m.mean, m.std)


def _images_per_s(
    runtimes: dict[str, ModelRuntime], batch: np.ndarray, seconds: float
) -> dict[str, float]:
    """Images/s of each runtime: len(batch) over its median call, in blocks of at least
    TIMED_CALLS calls and ``seconds``, one runtime at a time as the server will run it (taking
    turns call by call, each one's idle threads slow the other). Two passes, the second in
    reverse order; each runtime keeps its better block, so that a neighbour process that
    slowed the machine for a moment does not decide."""
    best: dict[str, float] = {}
    for order in (list(runtimes), list(reversed(runtimes))):
        for name in order:
            runtime = runtimes[name]
            runtime.predict(batch)  # warm-up: the other runtime's threads go quiet
            times: list[float] = []
            t0 = time.perf_counter()
            while len(times) < TIMED_CALLS or time.perf_counter() - t0 < seconds:
                t = time.perf_counter()
                runtime.predict(batch)
                times.append(time.perf_counter() - t)
            best[name] = max(best.get(name, 0.0), len(batch) / float(np.median(times)))
    return best


def _choose(candidates: list[Candidate]) -> tuple[str, str]:
    passed = [c for c in candidates if c.passed and c.images_per_s]
    if not passed:  # the reference always builds, and agrees with itself
        return REFERENCE, f"no runtime passed; {REFERENCE} is the reference"

    def speed(c: Candidate) -> float:
        return c.images_per_s or 0.0

    fastest = max(passed, key=speed)
    near = [c for c in passed if speed(c) * TIE_MARGIN >= speed(fastest)]
    best = min(near, key=lambda c: EXACTNESS.index(c.name))
    others = []
    for c in candidates:
        if c is best:
            continue
        if c.skipped:
            others.append(f"{c.name} not tried ({c.skipped})")
        elif not c.passed and c.agreement is not None:
            a = c.agreement
            others.append(
                f"{c.name} {speed(c):.0f} img/s but disagrees (max diff "
                f"{a.max_abs_diff:.3f}, same best direction {a.best_agreement:.0%})"
            )
        else:
            others.append(f"{c.name} {speed(c):.0f} img/s")
    why = "fastest that agrees with fp32" if best is fastest else "near the fastest, more exact"
    return best.name, f"{best.name}: {why} ({speed(best):.0f} img/s); " + "; ".join(others)
