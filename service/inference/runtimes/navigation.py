"""What each runtime cost navigation, measured: the records auto reads before it serves one.

``benchmarks/bench_runtime_navigation.py`` runs ``eval`` with a runtime and with fp32 torch on
the same val episodes and records, per runtime and CPU kind (:attr:`.cpu.CpuInfo.kind`), the
paired SPL difference and its interval (houses resampled). The records ship beside the default
model (``runtime-navigation.json``) and the model card lists them. A runtime whose record on
this CPU kind failed (mean below ``MAX_LOSS`` or the whole interval below zero) is never
served by auto; one with no record here needs the decision check only.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

NAVIGATION_FORMAT = "vlv-runtime-navigation"
DEFAULT_RECORDS = (
    Path(__file__).resolve().parents[2] / "model" / "default" / "runtime-navigation.json"
)
#: A runtime that loses more SPL than this against fp32, on average, fails.
MAX_LOSS = 0.01

Verdict = Literal["passed", "failed", "not validated"]


class NavigationFileError(ValueError):
    """The navigation records file is not one this server reads."""


@dataclass(frozen=True)
class NavigationRecord:
    """One paired evaluation: runtime minus fp32 torch, SPL, on episodes val episodes."""

    runtime: str
    cpu_kind: str
    cpu_name: str
    episodes: int
    spl_difference: float
    interval: tuple[float, float]
    command: str = ""

    @property
    def failed(self) -> bool:
        return self.spl_difference < -MAX_LOSS or self.interval[1] < 0.0

    def summary(self) -> str:
        lo, hi = self.interval
        return (
            f"SPL {self.spl_difference:+.3f} [{lo:+.3f}, {hi:+.3f}] against fp32 on "
            f"{self.episodes} val episodes ({self.cpu_name})"
        )

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["interval"] = list(self.interval)
        return out


def load_records(path: Path = DEFAULT_RECORDS) -> list[NavigationRecord]:
    """The records in path; none where the file is absent; NavigationFileError where it is
    not a records file."""
    if not path.is_file():
        return []
    try:
        data = json.loads(path.read_text())
        if data.get("format") != NAVIGATION_FORMAT:
            raise NavigationFileError(f"{path}: format {data.get('format')!r}")
        records = []
        for r in data["records"]:
            lo, hi = (float(v) for v in r["interval"])
            record = NavigationRecord(
                runtime=str(r["runtime"]),
                cpu_kind=str(r["cpu_kind"]),
                cpu_name=str(r.get("cpu_name", "")),
                episodes=int(r["episodes"]),
                spl_difference=float(r["spl_difference"]),
                interval=(lo, hi),
                command=str(r.get("command", "")),
            )
            if not all(math.isfinite(v) for v in (record.spl_difference, lo, hi)):
                raise ValueError(f"a record of {record.runtime} is not finite")
            records.append(record)
    except NavigationFileError:
        raise
    except (OSError, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise NavigationFileError(f"{path}: not a navigation records file ({exc})") from exc
    return records


def save_records(path: Path, records: list[NavigationRecord]) -> None:
    """Write records (sorted by runtime and CPU kind) as the file load_records reads."""
    ordered = sorted(records, key=lambda r: (r.runtime, r.cpu_kind))
    data = {"format": NAVIGATION_FORMAT, "records": [r.to_dict() for r in ordered]}
    path.write_text(json.dumps(data, indent=2) + "\n")


def verdict(
    records: list[NavigationRecord], runtime: str, cpu_kind: str
) -> tuple[Verdict, NavigationRecord | None]:
    """The runtime's verdict on this CPU kind, from its latest record there (the file's last)."""
    mine = [r for r in records if r.runtime == runtime and r.cpu_kind == cpu_kind]
    if not mine:
        return "not validated", None
    record = mine[-1]
    return ("failed" if record.failed else "passed"), record
