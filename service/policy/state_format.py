"""The stored session state's format: which versions this server writes and reads, and the
errors for a state it cannot use.

A state is ``SessionState.to_bytes()``: an .npz whose ``meta`` record names its format
(``vlv-session/<n>``). Replicas that share one store during a rolling upgrade may write a
version another replica does not read: that state is not broken, it is refused with
:class:`StateFormatUnknown` so an older replica never overwrites what a newer one wrote.
Anything else that does not decode into a consistent state is :class:`StateUnreadable`.
Pure: no web imports.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from client.vocabulary import DIRECTIONS

#: The family of every version's name; what follows the slash is the version number.
FORMAT_FAMILY = "vlv-session/"
#: The version this server writes.
STATE_FORMAT = FORMAT_FAMILY + "1"
#: The versions this server reads (a newer server lists the older ones it still reads).
READABLE_FORMATS: frozenset[str] = frozenset({STATE_FORMAT})


class StateUnreadable(ValueError):
    """A stored state that does not decode into a session: a partial write, a bug, a forgery.

    The HTTP layer answers 409 ``SESSION_CORRUPT``: retrying cannot help, deleting can.
    """


class StateFormatUnknown(StateUnreadable):
    """A state of a format version this server does not read (a newer replica wrote it).

    The HTTP layer answers 409 ``SESSION_FORMAT_UNSUPPORTED``; ``found`` is the version named.
    """

    def __init__(self, found: str) -> None:
        self.found = found
        readable = ", ".join(sorted(READABLE_FORMATS))
        super().__init__(f"the state is in format {found!r}; this server reads {readable}")


def written_format() -> str:
    """The format name ``to_bytes`` writes (read at each call: a test may stand in for a newer
    version by changing this module's constants)."""
    return STATE_FORMAT


def check_format(meta: Any) -> dict[str, Any]:
    """``meta`` if it is a state record in a readable format; else StateFormatUnknown (a
    version of the family this server does not read) or StateUnreadable."""
    if not isinstance(meta, dict):
        raise StateUnreadable(f"the state's record is a {type(meta).__name__}, not an object")
    found = meta.get("format")
    if isinstance(found, str) and found in READABLE_FORMATS:
        return meta
    if isinstance(found, str) and found.startswith(FORMAT_FAMILY) and len(found) <= 64:
        raise StateFormatUnknown(found)
    raise StateUnreadable(f"the state names no known format: {str(found)[:64]!r}")


#: Graph arrays: trailing shape (the first axis is the node count) and dtype kinds allowed.
_GRAPH_ARRAYS = {
    "xy": ((2,), "fiu"),
    "heading0": ((), "fiu"),
    "values": ((DIRECTIONS,), "fiu"),
    "detections": ((DIRECTIONS,), "fiu"),
    "open": ((DIRECTIONS,), "b"),
    "parent": ((), "iu"),
}


def check_arrays(arrays: Mapping[str, np.ndarray]) -> None:
    """Raise StateUnreadable unless the graph's arrays agree on one node count with the shapes
    and kinds ``to_bytes`` writes, and the trail, goals and map are well-shaped numbers."""
    nodes = None
    for name, (tail, kinds) in _GRAPH_ARRAYS.items():
        a = _array(arrays, name, kinds)
        if a.ndim != 1 + len(tail) or a.shape[1:] != tail:
            raise StateUnreadable(f"the state's {name} has shape {a.shape}")
        if nodes is not None and len(a) != nodes:
            raise StateUnreadable(f"the state's {name} has {len(a)} rows, not {nodes}")
        nodes = len(a)
    parent = arrays["parent"]
    if nodes and (parent.min() < -1 or parent.max() >= nodes):
        raise StateUnreadable("the state's parent links point outside the graph")
    for name in ("visited_xy", "last_goals_xy"):
        a = _array(arrays, name, "fiu")
        if a.ndim != 2 or a.shape[1] != 2:
            raise StateUnreadable(f"the state's {name} has shape {a.shape}")
    if "grid" in arrays and _array(arrays, "grid", "iu").ndim != 2:
        raise StateUnreadable("the state's map is not two-dimensional")


def _array(arrays: Mapping[str, np.ndarray], name: str, kinds: str) -> np.ndarray:
    if name not in arrays:
        raise StateUnreadable(f"the state has no {name}")
    a = arrays[name]
    if a.dtype.kind not in kinds:
        raise StateUnreadable(f"the state's {name} is of type {a.dtype}")
    return a
