"""What this CPU can do fast: its name and the instruction-set flags the runtimes care about.

bf16 is fast only where the CPU computes it (AMX tiles, ``amx_bf16``, or AVX-512's
``avx512_bf16``); elsewhere oneDNN emulates it, several times slower than fp32. INT8 kernels
use VNNI (``avx512_vnni``, ``avx_vnni``) where it exists; without it ONNX Runtime's 8-bit
products can saturate, so weights are quantized to 7 bits there (its ``reduce_range``).
"""

from __future__ import annotations

import functools
import platform
from dataclasses import dataclass
from pathlib import Path

BF16_FLAGS = ("amx_bf16", "avx512_bf16")
VNNI_FLAGS = ("avx512_vnni", "avx_vnni", "amx_int8")
#: Flags worth naming beside a throughput figure.
REPORTED_FLAGS = ("avx2", "avx512f", *VNNI_FLAGS, *BF16_FLAGS)


@dataclass(frozen=True)
class CpuInfo:
    """The CPU's model name and flags (lower case, as /proc/cpuinfo spells them)."""

    name: str
    flags: frozenset[str]

    @property
    def native_bf16(self) -> bool:
        return any(f in self.flags for f in BF16_FLAGS)

    @property
    def vnni(self) -> bool:
        return any(f in self.flags for f in VNNI_FLAGS)

    @property
    def kind(self) -> str:
        """What the runtimes' speed and numerics depend on, as one name: "amx" (AMX tiles),
        "avx512-vnni-bf16", "avx512-vnni", "avx512", "avx2" or "other". Navigation records
        (:mod:`.navigation`) are kept per kind."""
        if "amx_bf16" in self.flags or "amx_int8" in self.flags:
            return "amx"
        if "avx512f" in self.flags:
            if self.vnni and self.native_bf16:
                return "avx512-vnni-bf16"
            return "avx512-vnni" if self.vnni else "avx512"
        return "avx2" if "avx2" in self.flags else "other"

    def summary(self) -> dict[str, object]:
        """JSON-able: name, kind, the reported flags it has, and the two verdicts."""
        return {
            "name": self.name,
            "kind": self.kind,
            "flags": [f for f in REPORTED_FLAGS if f in self.flags],
            "native_bf16": self.native_bf16,
            "vnni": self.vnni,
        }


def parse_cpuinfo(text: str) -> CpuInfo:
    """The first processor's model name and flags from /proc/cpuinfo's text."""
    name, flags = "", frozenset()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip().lower()
        if key == "model name" and not name:
            name = value.strip()
        elif key in ("flags", "features") and not flags:
            flags = frozenset(value.lower().split())
    return CpuInfo(name=name or platform.processor() or platform.machine(), flags=flags)


@functools.lru_cache(maxsize=1)
def cpu_info(path: str = "/proc/cpuinfo") -> CpuInfo:
    """This machine's CPU (no flags where /proc/cpuinfo is absent: nothing counts as native)."""
    try:
        return parse_cpuinfo(Path(path).read_text(errors="replace"))
    except OSError:
        return CpuInfo(name=platform.processor() or platform.machine(), flags=frozenset())
