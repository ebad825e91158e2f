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

import contextlib
import math
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

from client.vocabulary import DIRECTIONS, is_category_name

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


@contextlib.contextmanager
def reading() -> Iterator[None]:
    """Any failure to decode stored bytes (they may be a partial write or a forgery: numpy,
    zipfile and json each raise their own kinds) as StateUnreadable, naming what failed."""
    try:
        yield
    except StateUnreadable:
        raise
    except Exception as exc:
        raise StateUnreadable(f"the stored state does not decode: {type(exc).__name__}") from exc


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


#: The bounds a session's numeric settings are created within (the API's SessionCreate schema
#: checks the same at creation; a test holds the two together): a stored config outside them
#: is unreadable. Pairs are inclusive; lambdas and distance_range_m bound each element.
CONFIG_BOUNDS: dict[str, tuple[float, float]] = {
    "lambdas": (-1e6, 1e6),
    "stop_distance_m": (0.0, 20.0),
    "stop_score_threshold": (0.0, 1.0),
    "map_resolution_m": (0.001, 10.0),
    "agent_radius_m": (0.0, 2.0),
    "k": (1, 1000),
    "angle_range_deg": (0.0, 180.0),
    "distance_range_m": (-10_000.0, 10_000.0),
    "backtrack_radius_m": (0.0, 10.0),
    "seed": (0, 2**63 - 1),
}
#: Largest inflation of the map by the agent's radius, cells (the API's MAX_INFLATION_CELLS).
MAX_INFLATION_CELLS = 50
_STATUSES = ("active", "stopped", "exhausted")
_ACTIONS = ("goal", "stop", "exhausted")
_LAST_KEYS = {"action", "goals_xy", "node", "direction", "score"}


def check_record(meta: dict[str, Any], config_fields: Mapping[str, Any], nodes: int) -> None:
    """Raise StateUnreadable unless the record holds what ``to_bytes`` writes: a config with
    exactly ``config_fields`` (name -> default, whose type each value must have) within
    CONFIG_BOUNDS, and the status, counters, pose, last answer and map of a ``nodes``-node
    graph."""
    config = _field(meta, "config", dict)
    if set(config) != set(config_fields):
        raise StateUnreadable("the state's config does not hold a session's settings")
    for name, default in config_fields.items():
        _check_setting(name, config[name], default)
    # Any class name: the served model's classes are checked where a session is created and
    # where its panorama's images are scored, so a state survives a change of model.
    if not is_category_name(config["category"]) or config["unknown"] not in ("free", "occupied"):
        raise StateUnreadable("the state's config names no category or unknown-cell rule")
    if config["agent_radius_m"] / config["map_resolution_m"] > MAX_INFLATION_CELLS:
        raise StateUnreadable("the state's agent radius is too many map cells")
    if _field(meta, "status", str) not in _STATUSES:
        raise StateUnreadable("the state's status is not one a session has")
    for name in ("calls", "pops"):
        if _field(meta, name, int) < 0:
            raise StateUnreadable(f"the state's {name} is negative")
    if not -1 <= _field(meta, "last_popped_node", int) < max(nodes, 1):
        raise StateUnreadable("the state's last popped node is not in the graph")
    if meta.get("pose") is not None:
        _numbers(meta, "pose", 3)
    _check_last(meta.get("last"), nodes)
    grid = meta.get("grid")
    if grid is not None:
        _field({"grid": grid}, "grid", dict)
        _numbers(grid, "origin_xy", 2)
        res = _number(grid.get("resolution_m"), "map resolution")
        if not CONFIG_BOUNDS["map_resolution_m"][0] <= res <= CONFIG_BOUNDS["map_resolution_m"][1]:
            raise StateUnreadable("the state's map resolution is out of bounds")


def _check_setting(name: str, value: Any, default: Any) -> None:
    """One config value: of its default's type (a tuple is a list of as many numbers), and a
    number within CONFIG_BOUNDS."""
    if isinstance(default, bool | str):
        if type(value) is not type(default):
            raise StateUnreadable(f"the state's config {name} is not a {type(default).__name__}")
        return
    if isinstance(default, tuple):
        if not isinstance(value, list) or len(value) != len(default):
            raise StateUnreadable(f"the state's config {name} is not {len(default)} numbers")
        values = value
    else:
        values = [value]
    lo, hi = CONFIG_BOUNDS[name]
    for v in values:
        if isinstance(default, int) and type(v) is not int:
            raise StateUnreadable(f"the state's config {name} is not an integer")
        if not lo <= _number(v, f"config {name}") <= hi:
            raise StateUnreadable(f"the state's config {name} is out of bounds")


def _check_last(last: Any, nodes: int) -> None:
    if last is None:
        return
    if not isinstance(last, dict) or set(last) != _LAST_KEYS:
        raise StateUnreadable("the state's last answer is not one")
    if last["action"] not in _ACTIONS or last["goals_xy"] is not None:
        raise StateUnreadable("the state's last answer is not one")
    node, direction = _field(last, "node", int), _field(last, "direction", int)
    if not (-1 <= node < max(nodes, 1) and -1 <= direction < DIRECTIONS):
        raise StateUnreadable("the state's last answer names no node and direction of its graph")
    _number(last["score"], "last score")


def _field(record: dict[str, Any], name: str, kind: type) -> Any:
    value = record.get(name)
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise StateUnreadable(f"the state's {name} is not a {kind.__name__}")
    return value


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise StateUnreadable(f"the state's {what} is not a finite number")
    return float(value)


def _numbers(record: dict[str, Any], name: str, n: int) -> None:
    value = record.get(name)
    if not isinstance(value, list) or len(value) != n:
        raise StateUnreadable(f"the state's {name} is not {n} numbers")
    for v in value:
        _number(v, name)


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
    for name in ("xy", "heading0", "values", "detections", "visited_xy", "last_goals_xy"):
        if not np.isfinite(arrays[name]).all():
            raise StateUnreadable(f"the state's {name} holds a number that is not finite")


def _array(arrays: Mapping[str, np.ndarray], name: str, kinds: str) -> np.ndarray:
    if name not in arrays:
        raise StateUnreadable(f"the state has no {name}")
    a = arrays[name]
    if a.dtype.kind not in kinds:
        raise StateUnreadable(f"the state's {name} is of type {a.dtype}")
    return a
