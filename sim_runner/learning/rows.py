"""Dataclasses of per-item arrays (frame sets, transitions): each numpy field holds one row per
item along its first axis, the other fields describe them all. ArrayRows gives such a class
its length and its subsets, so the arrays are listed once, in the fields."""

from __future__ import annotations

import dataclasses
from typing import TypeVar

import numpy as np

R = TypeVar("R", bound="ArrayRows")


class ArrayRows:
    """Mixin of a dataclass whose np.ndarray fields are rows of the same items."""

    def _arrays(self) -> dict[str, np.ndarray]:
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}  # type: ignore
        return {name: value for name, value in values.items() if isinstance(value, np.ndarray)}

    def __len__(self) -> int:
        """The items: the rows of the first array field."""
        return len(next(iter(self._arrays().values())))

    def subset(self: R, index: np.ndarray) -> R:
        """The items at index (an index array or a bool mask of len(self)): every array field's
        rows there (a copy), the other fields as they are."""
        rows = {name: value[index] for name, value in self._arrays().items()}
        return dataclasses.replace(self, **rows)  # type: ignore
