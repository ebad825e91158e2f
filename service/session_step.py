"""One step of a session (a ``next_goal`` call), end to end: decode, score, then lock, load,
step the high-level policy and save the session.

The web layer validates the request and hands it over as a :class:`GoalCall`, with the
:class:`StepLimits` it may cost; :func:`step_session` does the work in order and says where
the time went:

1. decode the map and the panorama's images, and make the images' small thumbnails that the
   live view shows (on a worker thread: PNG and JPEG decoding is CPU work);
2. score the images with the value model (every class: the session picks its own category's
   column of the model's class list), or take the robot's own panorama values;
3. under the session's lock: load its state, check the node cap, step the high-level policy and
   save the new state. A call the policy refuses (``PolicyInputError``), one over the node cap
   (:class:`NodeLimitReached`) and images for a category the model has no class for
   (``CategoryNotServed``) raise before the save, so the stored session is unchanged.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from client.grid import OccupancyGrid
from client.wire import decode_images
from service.pictures.thumbnails import panorama_thumbnails
from service.policy import Decision, Detection, SessionState
from service.policy.categories import CategoryNotServed
from service.policy.high_level import Feedback
from service.sessions.store import SessionStore

if TYPE_CHECKING:
    from service.inference.value_model import ValueModel


class NodeLimitReached(Exception):
    """The session already holds ``max_nodes`` nodes; a panorama would add one more."""

    def __init__(self, nodes: int, max_nodes: int) -> None:
        super().__init__(f"the session already has {nodes} nodes, the most it may have")
        self.nodes = nodes
        self.max_nodes = max_nodes


class EncodedGrid(Protocol):
    """A map as it travels (the API's ``Grid``): decoded on demand, within a cell budget."""

    def decode(self, max_cells: int) -> OccupancyGrid: ...


@dataclass(frozen=True)
class StepLimits:
    """What one call may cost: the map's cells, an image's longer side, all its images' pixels
    (the wire's decoding limits), and the nodes a session may hold."""

    max_grid_cells: int
    max_image_side: int
    max_request_pixels: int
    max_nodes: int


@dataclass(frozen=True)
class GoalCall:
    """One validated ``next_goal`` request.

    At most one of ``images`` (base64 panorama images, scored by the value model) and
    ``values`` (the robot's own 12 values for the session's category) is given.
    """

    pose: tuple[float, float, float]
    images: Sequence[str] | None = None
    values: Sequence[float] | None = None
    detections: Sequence[Sequence[Detection]] | None = None
    map: EncodedGrid | None = None
    feedback: Feedback | None = None


@dataclass(frozen=True)
class GoalOutcome:
    """The policy's answer, the session as saved, and the time per phase in milliseconds."""

    decision: Decision
    state: SessionState
    timings_ms: dict[str, float]


async def step_session(
    store: SessionStore,
    session_id: str,
    call: GoalCall,
    limits: StepLimits,
    value_model: ValueModel | None = None,
    deadline: float | None = None,
) -> GoalOutcome:
    """Run one call on the session; ``value_model`` is needed only when ``call.images`` is set.

    deadline: the ``time.monotonic()`` until which the caller waits for the model (the batcher
    refuses at once what its queue would keep longer); limits bound what the call may cost.

    Raises the store's errors (``SessionNotFound``, ``SessionStoreUnavailable``), the wire's
    ``WireError`` for an undecodable map or image, ``PolicyInputError`` and
    :class:`NodeLimitReached`; in every case the stored session is left as it was.
    """
    admission = None
    if call.images is not None and value_model is not None:
        admission = value_model.batcher.admit(len(call.images), deadline)  # before decoding
    t0 = time.perf_counter()
    grid, images, thumbnails = await asyncio.to_thread(_decode, call, limits)
    t1 = time.perf_counter()
    all_values = None  # (12, classes) from the model, or (12, 1) given by the robot
    classes = None  # the columns of all_values: the model's classes, or None for the robot's
    if images is not None:
        if value_model is None:
            raise ValueError("a panorama of images needs the value model")
        all_values = (await value_model.predict(images, deadline, admission)).max(axis=2)
        classes = value_model.metadata.classes
    elif call.values is not None:
        all_values = np.asarray(call.values, np.float64)[:, None]
    t2 = time.perf_counter()
    async with store.lock(session_id):
        state_bytes = await store.load(session_id)
        decision, state, new_bytes = await asyncio.to_thread(
            _advance,
            state_bytes,
            call,
            grid,
            all_values,
            classes,
            limits.max_nodes,
            thumbnails,
        )
        await store.save(session_id, new_bytes)
    t3 = time.perf_counter()
    timings = {"decode": (t1 - t0) * 1e3, "model": (t2 - t1) * 1e3, "policy": (t3 - t2) * 1e3}
    return GoalOutcome(decision, state, timings)


def _decode(
    call: GoalCall, limits: StepLimits
) -> tuple[OccupancyGrid | None, list[np.ndarray] | None, list[bytes]]:
    grid = call.map.decode(limits.max_grid_cells) if call.map is not None else None
    if call.images is None:
        return grid, None, []
    images = decode_images(
        call.images, max_side=limits.max_image_side, max_pixels=limits.max_request_pixels
    )
    return grid, images, panorama_thumbnails(images)


def _advance(
    state_bytes: bytes,
    call: GoalCall,
    grid: OccupancyGrid | None,
    all_values: np.ndarray | None,
    classes: Sequence[str] | None,
    max_nodes: int,
    thumbnails: Sequence[bytes] = (),
) -> tuple[Decision, SessionState, bytes]:
    """Load, step and re-serialise the session (on a worker thread). classes: all_values'
    columns (the model's class list), or None where the robot gave its category's values;
    thumbnails: the panorama's, kept with the node it adds."""
    state = SessionState.from_bytes(state_bytes)
    if all_values is not None and len(state.graph) >= max_nodes:
        raise NodeLimitReached(len(state.graph), max_nodes)
    values = None
    if all_values is not None:
        column = 0 if classes is None else _column(classes, state.config.category)
        values = all_values[:, column]
    decision = state.step(
        call.pose,
        panorama_values=values,
        detections=call.detections,
        grid=grid,
        feedback=call.feedback,
        thumbnails=thumbnails,
    )
    return decision, state, state.to_bytes()


def _column(classes: Sequence[str], category: str) -> int:
    """The model's column of category; CategoryNotServed where it has none."""
    if category not in classes:
        raise CategoryNotServed(category, classes)
    return list(classes).index(category)
