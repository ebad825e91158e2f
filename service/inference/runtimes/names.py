"""The model runtimes' names: the one list the settings, both command lines and the runtimes use.

Standard library only, importable on Python 3.9 without torch or pydantic: the evaluation
harness offers the same ``--runtime`` choices on its own Python.
"""

from __future__ import annotations

from typing import Literal, get_args

#: What ``VLV_RUNTIME`` (and ``--runtime``) takes: "auto", or one runtime by name. The
#: runtimes are listed most exact first: fp32 torch (the reference), fp32 ONNX Runtime, bf16
#: torch, INT8 ONNX Runtime; of two near-equally fast ones, auto serves the earlier.
RuntimeName = Literal["auto", "torch", "onnx", "bf16", "int8"]
#: Measure the runtimes this CPU runs at start-up and serve the fastest that decides as fp32.
AUTO = "auto"
#: Every value ``VLV_RUNTIME`` takes, "auto" first.
RUNTIME_CHOICES: tuple[str, ...] = get_args(RuntimeName)
#: The runtimes themselves, most exact first.
RUNTIMES: tuple[str, ...] = tuple(name for name in RUNTIME_CHOICES if name != AUTO)
#: fp32 torch: the reference the others are checked against, and what is served where no
#: runtime passes that check.
REFERENCE: str = RUNTIMES[0]
