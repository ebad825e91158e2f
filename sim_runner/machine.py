"""The machine a run is measured on, for its report: the CPU's model name."""

from __future__ import annotations

import platform
from pathlib import Path


def cpu_model() -> str | None:
    """The CPU's model name (the first ``model name`` of Linux's /proc/cpuinfo), None where
    unknown."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def cpu_name() -> str:
    """The CPU's model name, else the platform's processor string (or machine type)."""
    return cpu_model() or platform.processor() or platform.machine()
