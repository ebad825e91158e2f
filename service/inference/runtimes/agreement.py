"""Does a runtime score as fp32 does? Value-level agreement, and the runtime panoramas.

The figures here compare a runtime's values f(I, c) = max over actions of Q with fp32 torch's:
the largest difference over every view and class, and the share of (panorama, class) pairs whose
best of the 12 directions is fp32's. They no longer decide whether a runtime serves (the
decision check does: :mod:`.decisions`); ``auto`` and the runtime benchmark report them beside
it. ``VALUE_TOLERANCE`` and ``BEST_AGREEMENT`` are the old bar, kept for the benchmark's
tables. The panoramas that ship beside the default model (12 views each, rendered from
validation houses) calibrate INT8's activation ranges.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

PANORAMA_FORMAT = "vlv-runtime-panoramas"
#: Shipped beside the default model (service/model/default/), found by path: importing the
#: model package would load torch, which reading the panoramas does not need.
DEFAULT_PANORAMAS = (
    Path(__file__).resolve().parents[2] / "model" / "default" / "runtime-panoramas.npz"
)
#: Largest |f_runtime - f_fp32| over every view and class of the check set.
VALUE_TOLERANCE = 0.02
#: Least share of (panorama, class) pairs whose best direction is fp32's.
BEST_AGREEMENT = 0.97


class PanoramaFileError(ValueError):
    """The runtime panoramas file is missing or not one this server reads."""


def load_panoramas(path: Path = DEFAULT_PANORAMAS) -> np.ndarray:
    """(N, D, h, w, 3) uint8 panoramas from a file ``sim_runner runtime-panoramas`` wrote."""
    try:
        with np.load(path, allow_pickle=False) as data:
            manifest = json.loads(str(data["manifest"]))
            panoramas = data["panoramas"]
    except (OSError, KeyError, ValueError) as exc:
        raise PanoramaFileError(f"{path}: not a runtime panoramas file ({exc})") from exc
    if manifest.get("format") != PANORAMA_FORMAT:
        raise PanoramaFileError(f"{path}: format {manifest.get('format')!r}, not {PANORAMA_FORMAT}")
    if panoramas.dtype != np.uint8 or panoramas.ndim != 5 or panoramas.shape[-1] != 3:
        raise PanoramaFileError(f"{path}: panoramas of shape {panoramas.shape}, {panoramas.dtype}")
    return panoramas


@dataclass(frozen=True)
class Agreement:
    """How one runtime's values compare with fp32's on P panoramas of D directions."""

    panoramas: int
    max_abs_diff: float
    best_agreement: float

    def passes(
        self, tolerance: float = VALUE_TOLERANCE, best_share: float = BEST_AGREEMENT
    ) -> bool:
        return self.max_abs_diff <= tolerance and self.best_agreement >= best_share

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def agreement(reference: np.ndarray, values: np.ndarray) -> Agreement:
    """reference and values: (P, D, C) values f of P panoramas' D views for C classes."""
    if reference.shape != values.shape or reference.ndim != 3:
        raise ValueError(f"expected two (P, D, C) arrays, got {reference.shape}, {values.shape}")
    diff = float(np.abs(values.astype(np.float64) - reference).max()) if reference.size else 0.0
    same_best = reference.argmax(axis=1) == values.argmax(axis=1)  # (P, C)
    return Agreement(
        panoramas=int(reference.shape[0]),
        max_abs_diff=diff,
        best_agreement=float(same_best.mean()) if same_best.size else 1.0,
    )
