"""One step of a session (a next_goal call): the real policy, the real in-memory store."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from client.vocabulary import CATEGORIES, DIRECTIONS
from client.wire import WireError, encode_image
from service.config import Settings
from service.inference.batching import DynamicBatcher
from service.inference.loading import LoadedModel
from service.inference.runtimes.choice import RuntimeChoice
from service.inference.runtimes.torch_cpu import TorchRuntime
from service.inference.value_model import ValueModel
from service.model import untrained_model
from service.policy import PolicyInputError, SessionConfig, SessionState
from service.session_step import GoalCall, NodeLimitReached, StepLimits, step_session
from service.sessions import InMemorySessionStore

SETTINGS = Settings()
LIMITS = StepLimits(
    max_grid_cells=SETTINGS.max_grid_cells,
    max_image_side=SETTINGS.max_image_side,
    max_request_pixels=SETTINGS.max_request_pixels,
    max_nodes=2,
)
VALUES = [0.1 * i for i in range(DIRECTIONS)]


async def create(store: InMemorySessionStore, category: str = "bed") -> str:
    return await store.create(SessionState(SessionConfig.create(category, "vlv", None)).to_bytes())


def new_session(store: InMemorySessionStore, category: str = "bed") -> str:
    return asyncio.run(create(store, category))


def test_values_add_a_node_and_the_saved_state_is_the_answer() -> None:
    store = InMemorySessionStore()
    sid = new_session(store)
    call = GoalCall(pose=(0.0, 0.0, 0.0), values=VALUES)
    out = asyncio.run(step_session(store, sid, call, LIMITS))
    assert out.decision.action == "goal" and len(out.state.graph) == 1
    assert set(out.timings_ms) == {"decode", "model", "policy"}
    saved = SessionState.from_bytes(asyncio.run(store.load(sid)))
    assert len(saved.graph) == 1 and np.allclose(saved.graph.values[0], VALUES)
    # The policy popped the best direction (value 1.1, direction 11) first.
    assert out.decision.direction == int(np.argmax(VALUES))


def test_refused_calls_leave_the_session_as_it_was() -> None:
    store = InMemorySessionStore()
    sid = new_session(store)
    call = GoalCall(pose=(0.0, 0.0, 0.0), values=VALUES)
    for _ in range(LIMITS.max_nodes):
        asyncio.run(step_session(store, sid, call, LIMITS))
    before = asyncio.run(store.load(sid))
    with pytest.raises(NodeLimitReached) as err:
        asyncio.run(step_session(store, sid, call, LIMITS))
    assert (err.value.nodes, err.value.max_nodes) == (2, 2)
    with pytest.raises(PolicyInputError) as bad:
        asyncio.run(
            step_session(store, sid, GoalCall(pose=(0.0, 0.0, 0.0), feedback="reached"), LIMITS)
        )
    assert bad.value.code == "PANORAMA_REQUIRED"
    with pytest.raises(WireError) as broken:
        asyncio.run(
            step_session(store, sid, GoalCall(pose=(0.0, 0.0, 0.0), images=["%%"] * 12), LIMITS)
        )
    assert broken.value.code == "INVALID_BASE64"
    assert asyncio.run(store.load(sid)) == before


def test_images_are_scored_with_the_sessions_own_class() -> None:
    runtime = TorchRuntime(*untrained_model((32, 32)), threads=1)
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (32, 32, 3), dtype=np.uint8) for _ in range(DIRECTIONS)]
    encoded = [encode_image(im) for im in images]

    async def body() -> tuple[np.ndarray, object]:
        batcher = DynamicBatcher(runtime.predict, max_batch_size=64, max_wait_s=0.0)
        await batcher.start()
        try:
            model = ValueModel(LoadedModel("untrained", RuntimeChoice(runtime, "torch")), batcher)
            store = InMemorySessionStore()
            sid = await create(store, "toilet")
            out = await step_session(
                store, sid, GoalCall((0.0, 0.0, 0.0), images=encoded), LIMITS, model
            )
            q = await model.predict(images)
            return q, out
        finally:
            await batcher.stop()

    q, out = asyncio.run(body())
    expected = q.max(axis=2)[:, CATEGORIES.index("toilet")]
    assert np.allclose(out.state.graph.values[0], expected, atol=1e-6)
    assert not np.allclose(expected, q.max(axis=2)[:, CATEGORIES.index("bed")])
