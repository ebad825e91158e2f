"""numpy-quaternion's ``quaternion`` type, as much of it as the test double needs.

habitat-sim 0.3.x's ``Agent.get_state()`` returns ``AgentState.rotation`` as a
``quaternion.quaternion`` (numpy-quaternion; constructed ``quaternion(w, x, y, z)``, with
``real``/``imag`` and the Hamilton product); ``Agent.set_state`` turns a list or array of
``[x, y, z, w]`` coefficients into one with ``habitat_sim.utils.common.quat_from_coeffs``.
numpy-quaternion is not installed here, so this stands in for it: deliberately not a numpy
array, so that code treating a returned rotation as an ``[x, y, z, w]`` array fails as it
would with the real type.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


class quaternion:  # numpy-quaternion's name
    __slots__ = ("w", "x", "y", "z")

    def __init__(self, w: float = 0.0, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> None:
        self.w, self.x, self.y, self.z = float(w), float(x), float(y), float(z)

    @property
    def real(self) -> float:
        return self.w

    @real.setter
    def real(self, value: float) -> None:
        self.w = float(value)

    @property
    def imag(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z], dtype=np.float64)

    @imag.setter
    def imag(self, value: Any) -> None:
        self.x, self.y, self.z = (float(v) for v in np.asarray(value, dtype=np.float64))

    @property
    def components(self) -> np.ndarray:
        return np.array([self.w, self.x, self.y, self.z], dtype=np.float64)

    def norm(self) -> float:
        """numpy-quaternion's norm: the Cayley norm, the *square* of the magnitude."""
        return self.w**2 + self.x**2 + self.y**2 + self.z**2

    def __abs__(self) -> float:
        return math.sqrt(self.norm())

    def conjugate(self) -> quaternion:
        return quaternion(self.w, -self.x, -self.y, -self.z)

    def inverse(self) -> quaternion:
        n = self.norm()
        c = self.conjugate()
        return quaternion(c.w / n, c.x / n, c.y / n, c.z / n)

    def normalized(self) -> quaternion:
        m = abs(self)
        return quaternion(self.w / m, self.x / m, self.y / m, self.z / m)

    def __mul__(self, o: quaternion) -> quaternion:
        if not isinstance(o, quaternion):
            return NotImplemented
        return quaternion(
            self.w * o.w - self.x * o.x - self.y * o.y - self.z * o.z,
            self.w * o.x + self.x * o.w + self.y * o.z - self.z * o.y,
            self.w * o.y - self.x * o.z + self.y * o.w + self.z * o.x,
            self.w * o.z + self.x * o.y - self.y * o.x + self.z * o.w,
        )

    def __eq__(self, o: object) -> bool:
        return isinstance(o, quaternion) and bool(np.all(self.components == o.components))

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"quaternion({self.w}, {self.x}, {self.y}, {self.z})"
