"""``VLV_RUNTIME=auto``: measure the runtimes this CPU can run, serve the fastest that decides as
fp32 does.

At start-up each candidate is built on the model and

1. checked against fp32 torch on the recorded decision situations (:mod:`.decisions`): the
   runtime scores every panorama of them, the sessions are replayed with its values and with
   fp32's, and it passes where it picks fp32's goal in at least 95% of the situations and keeps
   each panorama's ranking (values within a quarter of the panorama's spread); the value-level
   figures (:mod:`.agreement`: the largest value gap, the same best direction) are reported
   beside, not required;
2. refused where the model card's navigation record (:mod:`.navigation`) says the runtime
   cost navigation on this kind of CPU; a runtime with no record for this CPU kind needs the
   decision check only, and the selection says so;
3. timed: images/s on one 12-image panorama, from the median of at least 4 calls (and
   ``timing_s`` seconds), one runtime at a time, twice (see ``_images_per_s``).

The fastest candidate that passes serves; where a more exact one is within ``TIE_MARGIN`` of
it, that one does (exactness order: ``names.RUNTIMES``, torch, onnx, bf16, int8). bf16 is a
candidate only where the CPU computes it natively (:mod:`.cpu`); ONNX Runtime's two only where
it is installed. What was measured and why the winner won is kept in a :class:`Selection`,
which the server logs and reports in ``/v1/model``. Each step is logged as it starts and ends
(the candidates, each build and its check, the timing and each speed), so a server that is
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
    DEFAULT_PANORAMAS,
    Agreement,
    PanoramaFileError,
    agreement,
    load_panoramas,
)
from service.inference.runtimes.base import ModelRuntime
from service.inference.runtimes.build import make_runtime
from service.inference.runtimes.cpu import cpu_info
from service.inference.runtimes.decisions import (
    DECISION_AGREEMENT,
    DEFAULT_SITUATIONS,
    RANKING_AGREEMENT,
    RELATIVE_TOLERANCE,
    DecisionAgreement,
    Situations,
    SituationsFileError,
    decision_agreement,
    load_situations,
)
from service.inference.runtimes.int8 import RANGE_PANORAMAS, Int8Runtime
from service.inference.runtimes.names import REFERENCE, RUNTIMES
from service.inference.runtimes.navigation import (
    DEFAULT_RECORDS,
    NavigationFileError,
    NavigationRecord,
    Verdict,
    load_records,
    verdict,
)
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
#: Panoramas scored per forward pass of the check.
CHUNK = 4
#: The runtimes exact by construction (fp32): they need no situations to be served.
FP32 = ("torch", "onnx")


@dataclass(frozen=True)
class Candidate:
    """One runtime as auto saw it: not tried (why), or its speed, its decisions against fp32's
    on the situations (and its values' agreement, reported) and its navigation record here."""

    name: str
    images_per_s: float | None = None
    agreement: Agreement | None = None
    skipped: str | None = None
    decisions: DecisionAgreement | None = None
    navigation: Verdict = "not validated"
    navigation_record: NavigationRecord | None = None

    @property
    def passed(self) -> bool:
        if self.skipped is not None or self.navigation == "failed":
            return False
        if self.decisions is None:  # no situations: only the exact runtimes may serve
            return self.name in FP32
        return self.decisions.passes()

    def to_dict(self) -> dict[str, Any]:
        record = self.navigation_record
        return {
            "name": self.name,
            "images_per_s": None if self.images_per_s is None else round(self.images_per_s, 1),
            "decisions": None if self.decisions is None else self.decisions.to_dict(),
            "agreement": None if self.agreement is None else self.agreement.to_dict(),
            "navigation": self.navigation,
            "navigation_record": None if record is None else record.to_dict(),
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
    situations: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "chosen": self.chosen,
            "reason": self.reason,
            "acceptance": {
                "same_decision": DECISION_AGREEMENT,
                "ranking": RANKING_AGREEMENT,
                "relative_tolerance": RELATIVE_TOLERANCE,
                "situations": self.situations,
            },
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
    situations: Situations | None = None,
    records: list[NavigationRecord] | None = None,
) -> tuple[ModelRuntime, Selection]:
    """The runtime auto serves for model, and the Selection that says why (module doc).

    panoramas: (N, 12, h, w, 3) uint8 INT8 takes its activation ranges from (the first
    RANGE_PANORAMAS); None: the shipped runtime panoramas. situations: the decision check's;
    None: the shipped ones. Without situations only the exact fp32 runtimes compete, on
    speed alone. records: the navigation records; None: the shipped ones.
    """
    t0 = time.perf_counter()
    if panoramas is None:
        panoramas = _shipped(load_panoramas, DEFAULT_PANORAMAS, PanoramaFileError)
    if situations is None:
        situations = _shipped(load_situations, DEFAULT_SITUATIONS, SituationsFileError)
    if records is None:
        records = _shipped(load_records, DEFAULT_RECORDS, NavigationFileError) or []
    if situations is not None and not _served(situations, metadata):
        log.warning("runtime auto: the situations are of categories the model does not serve")
        situations = None
    range_images = None
    if panoramas is not None:
        range_images = panoramas[:RANGE_PANORAMAS]
    elif situations is not None:
        range_images = situations.panoramas[:RANGE_PANORAMAS]

    checker = _Checker(situations, metadata) if situations is not None else None
    timing_batch = _timing_batch(situations, metadata)
    built: dict[str, ModelRuntime] = {}
    checks: dict[str, tuple[Agreement, DecisionAgreement]] = {}
    navigation = {name: verdict(records, name, cpu_info().kind) for name in RUNTIMES}
    names = candidate_names()
    skipped = _not_tried(names, checker is not None, navigation, range_images is not None)
    _log_candidates(names, skipped)
    for name, _ in names:
        if name in skipped:
            continue
        log.info("runtime auto: %s: building it and checking its decisions", name)
        t_build = time.perf_counter()
        try:
            runtime = _build(name, model, metadata, threads, range_images)
        except Exception as exc:  # an optional runtime that cannot run here must not stop auto
            log.warning("runtime auto: %s failed to build: %s", name, exc)
            skipped[name] = f"failed to build: {exc}"
            continue
        built[name] = runtime
        if checker is not None:
            checks[name] = checker.check(runtime)
            _log_check(name, *checks[name], time.perf_counter() - t_build)
    log.info("runtime auto: timing %s on one panorama", ", ".join(built))
    speeds = _images_per_s(built, timing_batch, timing_s)
    for name, speed in speeds.items():
        log.info("runtime auto: %s: %.0f images/s", name, speed)
    candidates = [
        Candidate(
            name,
            speeds.get(name),
            checks.get(name, (None, None))[0],
            skipped.get(name),
            checks.get(name, (None, None))[1],
            *navigation[name],
        )
        for name, _ in names
    ]
    chosen, reason = _choose(candidates)
    count = 0 if checker is None else situations.count  # type: ignore[union-attr]
    selection = Selection(chosen, reason, tuple(candidates), time.perf_counter() - t0, count)
    return built[chosen], selection


def _not_tried(
    names: list[tuple[str, str | None]],
    checked: bool,
    navigation: dict[str, tuple[Verdict, NavigationRecord | None]],
    has_ranges: bool,
) -> dict[str, str]:
    """Why each runtime auto will not try is not tried: not on this machine (names), no
    situations to check a lower-precision one on, a failed navigation record on this CPU kind,
    no panoramas for INT8's ranges."""
    skipped = {}
    for name, why in names:
        if why is None and name not in FP32:
            said, record = navigation[name]
            if not checked:
                why = "no decision situations to check it on"
            elif said == "failed" and record is not None:
                why = f"its navigation check failed on this CPU kind ({record.summary()})"
            elif name == "int8" and not has_ranges:
                why = "no panoramas to take its ranges from"
        if why is not None:
            skipped[name] = why
    return skipped


def _shipped(load: Any, path: Any, error: type[Exception]) -> Any:
    """What load(path) reads, or None (logged) where the shipped file is missing or bad."""
    try:
        return load(path)
    except error as exc:
        log.warning("runtime auto: %s; only fp32 runtimes are considered", exc)
        return None


def _served(situations: Situations, metadata: ModelMetadata) -> bool:
    return all(e.config.category in metadata.classes for e in situations.episodes)


def _log_candidates(names: list[tuple[str, str | None]], skipped: dict[str, str]) -> None:
    tried = [name for name, _ in names if name not in skipped]
    cpu = cpu_info()
    log.info(
        "runtime auto: measuring %s on this CPU (%s, kind %s)%s",
        ", ".join(tried),
        cpu.name or "unknown",
        cpu.kind,
        "".join(f"; {name} not tried: {why}" for name, why in skipped.items()),
    )


def _log_check(name: str, values: Agreement, result: DecisionAgreement, seconds: float) -> None:
    log.info(
        "runtime auto: %s: %s fp32 in %d situations (same decision %.0f%%, ranking kept %.0f%%;"
        " max value diff %.4f, same best direction %.0f%%), %.1f s%s",
        name,
        "decides as" if result.passes() else "does not decide as",
        result.situations,
        100 * result.same_decision,
        100 * result.ranking,
        values.max_abs_diff,
        100 * values.best_agreement,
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
    """A runtime's values on the situations' panoramas, CHUNK panoramas per forward pass,
    against fp32 torch's (the first runtime checked, kept): the decisions and the values."""

    def __init__(self, situations: Situations, metadata: ModelMetadata) -> None:
        self._situations = situations
        self._metadata = metadata
        self._reference: np.ndarray | None = None

    def values(self, runtime: ModelRuntime) -> np.ndarray:
        """(M, 12, C) f of every panorama."""
        m = self._metadata
        panoramas = self._situations.panoramas
        out = []
        for k in range(0, len(panoramas), CHUNK):
            chunk = panoramas[k : k + CHUNK]
            batch = preprocess(
                list(chunk.reshape(-1, *chunk.shape[2:])), m.input_size, m.mean, m.std
            )
            out.append(values(runtime.predict(batch)).reshape(len(chunk), chunk.shape[1], -1))
        return np.concatenate(out)

    def check(self, runtime: ModelRuntime) -> tuple[Agreement, DecisionAgreement]:
        """The runtime's value agreement and decision agreement with fp32 torch, which is
        checked first and agrees with itself by definition."""
        if self._reference is None:
            if runtime.name != REFERENCE:
                raise RuntimeError(f"the {REFERENCE} reference must be checked first")
            self._reference = self.values(runtime)
            got = self._reference
        else:
            got = self.values(runtime)
        classes = self._metadata.classes
        return (
            agreement(self._reference, got),
            decision_agreement(self._situations, classes, self._reference, got),
        )


def _timing_batch(situations: Situations | None, metadata: ModelMetadata) -> np.ndarray:
    """One panorama's 12 views (random ones without situations), preprocessed."""
    m = metadata
    if situations is None:
        rng = np.random.default_rng(0)
        return rng.standard_normal((12, 3, *m.input_size)).astype(np.float32)
    return preprocess(list(situations.panoramas[0]), m.input_size, m.mean, m.std)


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
        elif not c.passed and c.decisions is not None:
            d = c.decisions
            others.append(
                f"{c.name} {speed(c):.0f} img/s but decides otherwise (same decision "
                f"{d.same_decision:.0%}, ranking kept {d.ranking:.0%})"
            )
        else:
            others.append(f"{c.name} {speed(c):.0f} img/s")
    why = "fastest that decides as fp32" if best is fastest else "near the fastest, more exact"
    checked = ""
    if best.name not in FP32:
        checked = (
            f", navigation validated on this CPU kind: {best.navigation_record.summary()}"
            if best.navigation == "passed" and best.navigation_record is not None
            else ", navigation not validated on this CPU kind: the decision check only"
        )
    return best.name, f"{best.name}: {why} ({speed(best):.0f} img/s{checked}); " + "; ".join(others)
