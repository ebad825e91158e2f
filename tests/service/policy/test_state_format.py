"""A stored state that is not what ``to_bytes`` wrote is refused with StateUnreadable (or its
StateFormatUnknown), never another exception, and what does decode can be used.

Hypothesis mutates a real state (with nodes, a map, a last answer): its bytes (cut short,
bytes overwritten), its JSON record (any field replaced by any JSON value) and its arrays
(other shapes and types). Each is decoded, summarised, stepped, drawn and viewed: the only
exceptions allowed are StateUnreadable from the decoding and PolicyInputError (a call the
session refuses) from the step.
"""

from __future__ import annotations

import contextlib
import io
import json
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from client.grid import OccupancyGrid
from service.live_view import live_view
from service.pictures import render_session_png, session_picture
from service.policy import (
    PolicyInputError,
    SessionConfig,
    SessionState,
    StateFormatUnknown,
    StateUnreadable,
)


def real_state() -> bytes:
    data = np.zeros((60, 60), np.int8)
    data[0, :] = data[-1, :] = 100
    s = SessionState(SessionConfig.create("couch", seed=3))
    grid = OccupancyGrid(data, 0.05, (-1.5, -1.5))
    values = np.linspace(0.1, 0.9, 12)
    s.step((0.0, 0.0, 0.0), panorama_values=values, grid=grid)
    s.step((0.2, 0.1, 0.5), panorama_values=values[::-1], feedback="reached")
    return s.to_bytes()


STATE = real_state()


def parts(data: bytes) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        arrays = {name: z[name] for name in z.files}
    return json.loads(arrays.pop("meta").tobytes()), arrays


def packed(meta: Any, arrays: dict[str, np.ndarray]) -> bytes:
    out = io.BytesIO()
    np.savez(out, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays)
    return out.getvalue()


def use(data: bytes) -> None:
    """Everything the routes do with a stored state; only the documented errors may escape."""
    with contextlib.suppress(StateUnreadable):
        SessionState.summary(data)
    try:
        state = SessionState.from_bytes(data)
    except StateUnreadable:
        return
    render_session_png(session_picture(state), max_side_px=64)
    live_view(state, "sid", version="")
    state.to_bytes()
    with contextlib.suppress(PolicyInputError):
        state.step((0.1, 0.1, 0.0), panorama_values=np.full(12, 0.5), feedback="reached")


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner),
    max_leaves=8,
)


def paths(meta: dict[str, Any]) -> list[tuple[str, ...]]:
    """Every key path of the record (config's fields included)."""
    out = []
    for key, value in meta.items():
        out.append((key,))
        if isinstance(value, dict):
            out += [(key, sub) for sub in value]
    return out


META, ARRAYS = parts(STATE)
PATHS = paths(META)
PROFILE = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
)


@PROFILE
@given(cut=st.integers(0, len(STATE) - 1))
def test_a_state_cut_short_is_unreadable(cut: int) -> None:
    with pytest.raises(StateUnreadable):
        SessionState.from_bytes(STATE[:cut])
    use(STATE[:cut])


@PROFILE
@given(at=st.integers(0, len(STATE) - 1), junk=st.binary(min_size=1, max_size=8))
def test_a_state_with_bytes_overwritten_is_read_or_refused(at: int, junk: bytes) -> None:
    use(STATE[:at] + junk + STATE[at + len(junk) :])


@PROFILE
@given(path=st.sampled_from(PATHS), value=json_values)
def test_a_record_field_replaced_by_any_json_is_read_or_refused(
    path: tuple[str, ...], value: Any
) -> None:
    meta = json.loads(json.dumps(META))
    target = meta
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    use(packed(meta, ARRAYS))


@PROFILE
@given(
    name=st.sampled_from(sorted(ARRAYS)),
    shape=st.lists(st.integers(0, 13), max_size=3),
    dtype=st.sampled_from(["f8", "i8", "?", "u1", "U2", "c16"]),
)
def test_an_array_of_another_shape_or_type_is_read_or_refused(
    name: str, shape: list[int], dtype: str
) -> None:
    arrays = {**ARRAYS, name: np.zeros(shape, dtype)}
    use(packed(META, arrays))


@PROFILE
@given(record=json_values)
def test_any_json_record_is_read_or_refused(record: Any) -> None:
    use(packed(record, ARRAYS))


def test_format_versions() -> None:
    for found in ("vlv-session/2", "vlv-session/0", "vlv-session/x"):
        with pytest.raises(StateFormatUnknown) as caught:
            SessionState.from_bytes(packed({**META, "format": found}, ARRAYS))
        assert caught.value.found == found
        with pytest.raises(StateFormatUnknown):
            SessionState.summary(packed({**META, "format": found}, ARRAYS))
    for other in (None, 1, "vlv-session", "other/1", "vlv-session/" + "9" * 100):
        with pytest.raises(StateUnreadable) as caught:
            SessionState.from_bytes(packed({**META, "format": other}, ARRAYS))
        assert not isinstance(caught.value, StateFormatUnknown), other
    assert SessionState.from_bytes(STATE).calls == 2


def test_the_stored_configs_bounds_are_the_apis() -> None:
    """CONFIG_BOUNDS (what a stored config must be within) and SessionCreate (what a session is
    created within) say the same, so no session the API made is ever refused as unreadable."""
    from service.api import schemas
    from service.api.schemas import SessionCreate
    from service.policy.state_format import CONFIG_BOUNDS, MAX_INFLATION_CELLS

    assert MAX_INFLATION_CELLS == schemas.MAX_INFLATION_CELLS

    props = SessionCreate.model_json_schema()["properties"]
    for name, (lo, hi) in CONFIG_BOUNDS.items():
        schema = props[name]
        schema = next(s for s in schema.get("anyOf", [schema]) if s.get("type") != "null")
        schema = schema.get("items", schema)
        low = schema.get("minimum", schema.get("exclusiveMinimum"))
        assert (low, schema["maximum"]) == (lo, hi), name
    assert set(CONFIG_BOUNDS) | {"category", "method", "unknown", "policy_stop"} | {
        "backtrack_rejection"
    } == set(props)
