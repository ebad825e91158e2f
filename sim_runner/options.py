"""Option dataclasses filled from what holds their values under the same names: a command's
parsed ``argparse.Namespace`` (EvalOptions, SimOptions, TrainOptions, CheckSettings...) or
another options object (a QConfig from the TrainOptions of a run)."""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

T = TypeVar("T")


def options_from(cls: type[T], source: Any, **given: Any) -> T:
    """``cls(...)``: each field from ``given`` where it is there, else from the attribute of
    its name on ``source`` where that has one, else the field's default.

    Only cls's own fields are read from source, so a Namespace's other options are ignored; a
    field whose option means something else, or which the caller computes, goes in ``given``
    (a name that is no field of cls is a TypeError, as in any call of cls).
    """
    values = {
        f.name: getattr(source, f.name)
        for f in dataclasses.fields(cls)
        if f.init and f.name not in given and hasattr(source, f.name)
    }
    return cls(**values, **given)
