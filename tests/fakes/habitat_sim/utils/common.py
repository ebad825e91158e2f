"""habitat_sim.utils.common of the test double: habitat-sim 0.3.x's conversions between
quaternions and ``[x, y, z, w]`` coefficients (the same formulas; numpy-quaternion's type is
the double's stand-in, habitat_sim._quaternion)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from habitat_sim._quaternion import quaternion


def quat_from_coeffs(coeffs: Sequence[float] | np.ndarray) -> quaternion:
    """A quaternion from ``[b, c, d, a]`` coefficients, q = a + bi + cj + dk."""
    quat = quaternion(1, 0, 0, 0)
    quat.real = coeffs[3]
    quat.imag = coeffs[0:3]
    return quat


def quat_to_coeffs(quat: quaternion) -> np.ndarray:
    """``[b, c, d, a]`` of q = a + bi + cj + dk."""
    coeffs = np.empty(4)
    coeffs[0:3] = quat.imag
    coeffs[3] = quat.real
    return coeffs


def quat_from_angle_axis(theta: float, axis: Any) -> quaternion:
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    s = np.sin(theta / 2)
    return quaternion(np.cos(theta / 2), *(s * axis))


def quat_rotate_vector(q: quaternion, v: Any) -> np.ndarray:
    vq = quaternion(0, 0, 0, 0)
    vq.imag = v
    return (q * vq * q.inverse()).imag
