"""habitat_sim.utils.common of the test double: rotations are already [x, y, z, w] arrays."""

from __future__ import annotations

from typing import Any

import numpy as np


def quat_to_coeffs(q: Any) -> np.ndarray:
    return np.asarray(q, dtype=np.float64)


def quat_from_coeffs(c: Any) -> np.ndarray:
    return np.asarray(c, dtype=np.float64)
