"""A server-side dynamic batcher: concurrent requests share model forward passes.

Like Triton's dynamic batcher and Ray Serve's ``@serve.batch``: a request waits at most
``max_wait_s`` (counted from the oldest waiting request) for others to join, and a forward pass
holds at most ``max_batch_size`` images. Forward passes run one at a time on a dedicated worker
thread, so the event loop stays free to decode and queue the next batch meanwhile.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

Predict = Callable[[np.ndarray], np.ndarray]
#: Called after each forward pass with (images, requests, seconds).
OnBatch = Callable[[int, int, float], None]


class Overloaded(Exception):
    """The queue holds ``queued`` images; ``requested`` more would pass ``max_queued``."""

    def __init__(
        self, queued: int, requested: int, max_queued: int | None, retry_after_s: float
    ) -> None:
        super().__init__(f"{queued} images are queued; {requested} more would wait too long")
        self.queued = queued
        self.requested = requested
        self.max_queued = max_queued
        self.retry_after_s = retry_after_s


class DeadlineMissed(Exception):
    """A queued request's deadline would pass before its forward pass ended: dropped unrun."""

    def __init__(self, late_s: float) -> None:
        super().__init__(f"dropped from the queue: it would have been {late_s:.2f} s late")
        self.late_s = late_s


@dataclass(frozen=True)
class Admission:
    """A request let into the queue: when, and how long the queue was expected to keep it.

    base_s is the queue's own estimate (the forward pass running, the images ahead, its own);
    the batcher learns how far requests' real times, from admission to answer (decoding
    included), fall from it.
    """

    at: float  # time.monotonic()
    base_s: float


@dataclass(eq=False)  # compared by identity: removed from the queue by identity
class _Item:
    batch: np.ndarray  # (n, ...) inputs of one request (or one chunk of it)
    future: asyncio.Future[np.ndarray]
    enqueued: float = field(default_factory=time.monotonic)
    deadline: float | None = None  # time.monotonic() by which its caller wants the answer


class DynamicBatcher:
    """Merge concurrent ``submit`` calls into forward passes of ``predict``.

    predict: (B, ...) float32 -> (B, ...) outputs, row i for input row i; called on one thread.
    enabled=False runs every request as its own forward pass (on the same worker thread), the
    baseline the benchmark compares against.
    on_idle: called once on the worker thread when no request has come for ``idle_after_s``
    after a forward pass (the server gives freed memory back to the OS there); batching only.
    max_queued: the most images waiting for a forward pass; a request that would pass it is
    refused at once with :class:`Overloaded` (admission control, as Triton's queue policy), and
    a caller that stops waiting (cancelled) leaves the queue.
    """

    def __init__(
        self,
        predict: Predict,
        max_batch_size: int = 64,
        max_wait_s: float = 0.005,
        *,
        enabled: bool = True,
        on_batch: OnBatch | None = None,
        on_queue: Callable[[int], None] | None = None,
        on_idle: Callable[[], object] | None = None,
        idle_after_s: float = 2.0,
        max_queued: int | None = None,
    ) -> None:
        if max_batch_size < 1:
            raise ValueError("max_batch_size must be >= 1")
        self.max_queued = max_queued
        self._seconds_per_image = 0.01  # a running estimate, for Retry-After
        # How far admitted requests' times fall from the queue's estimate: mean and deviation.
        self._error_mean_s = 0.0
        self._error_dev_s = 0.0
        self._running_rows = 0  # images in the forward pass running now
        self._running_since = 0.0
        self.predict = predict
        self.max_batch_size = max_batch_size
        self.max_wait_s = max_wait_s
        self.enabled = enabled
        self._on_batch = on_batch
        self._on_queue = on_queue
        self._on_idle = on_idle
        self.idle_after_s = idle_after_s
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="forward")
        self._pending: deque[_Item] = deque()
        self._queued_rows = 0
        self._wakeup: asyncio.Event | None = None
        self._worker: asyncio.Task[None] | None = None

    async def start(self) -> None:
        """Start the batching loop on the running event loop."""
        self._wakeup = asyncio.Event()
        if self.enabled and self._worker is None:
            self._worker = asyncio.create_task(self._run(), name="dynamic-batcher")

    async def stop(self) -> None:
        """Finish queued work, then stop the loop and the worker thread."""
        if self._worker is not None:
            while self._pending:
                await asyncio.sleep(0.001)
            self._worker.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._worker
            self._worker = None
        self._executor.shutdown(wait=True)

    async def submit(
        self,
        batch: np.ndarray,
        deadline: float | None = None,
        admission: Admission | None = None,
    ) -> np.ndarray:
        """Run ``predict`` on ``batch`` (n >= 1 rows), sharing forward passes with other callers.

        deadline: the ``time.monotonic()`` by which the caller wants the answer; a request the
        queue would keep past it (see :meth:`admit`) is refused at once with
        :class:`Overloaded`, rather than queued only to be dropped. admission: the caller's
        earlier :meth:`admit` for these images (before it decoded them), which the batcher
        learns from.
        """
        if len(batch) == 0:
            raise ValueError("empty batch")
        if self._wakeup is None:
            raise RuntimeError("DynamicBatcher.start() was not called")
        if not self.enabled:
            return await self._forward_alone(batch)
        if admission is None:
            admission = self.admit(len(batch), deadline)
        else:  # the queue may have grown while the caller decoded: its own estimate only
            self._check(len(batch), deadline, margin_s=0.0)
        loop = asyncio.get_running_loop()
        # A request larger than one forward pass is cut into chunks that batch independently.
        chunks = [
            batch[i : i + self.max_batch_size] for i in range(0, len(batch), self.max_batch_size)
        ]
        items = [_Item(chunk, loop.create_future(), deadline=deadline) for chunk in chunks]
        for item in items:
            self._pending.append(item)
            self._queued_rows += len(item.batch)
        futures = [item.future for item in items]
        self._report_queue()
        self._wakeup.set()
        try:
            results = await asyncio.gather(*futures)
        except (asyncio.CancelledError, DeadlineMissed):
            self._drop(items)  # the caller is gone, or too late: its other chunks never run
            self._learn(admission)  # a lower bound on its time: it took at least this long
            raise
        self._learn(admission)
        return results[0] if len(results) == 1 else np.concatenate(results)

    def admit(self, images: int, deadline: float | None = None) -> Admission:
        """Let ``images`` more in, or raise :class:`Overloaded`; callers ask before spending
        work on a request (decoding its images).

        Refused: images that would pass ``max_queued``, and a request with a ``deadline``
        (``time.monotonic()``) that it would pass by the expected time: the forward pass
        running, the images queued ahead and its own at the measured seconds per image, plus
        (unless the model is idle) the mean and twice the mean deviation of how far earlier
        requests' real times fell from that. A request let in whose deadline would still pass
        before its forward pass ends is dropped when its turn comes (:class:`DeadlineMissed`),
        unrun.
        """
        return self._check(images, deadline, self._error_mean_s + 2.0 * self._error_dev_s)

    def _check(self, images: int, deadline: float | None, margin_s: float) -> Admission:
        now = time.monotonic()
        per_image = self._seconds_per_image
        running_left = max(0.0, self._running_rows * per_image - (now - self._running_since))
        base = running_left + (self._queued_rows + images) * per_image + self.max_wait_s
        if not self.enabled:
            return Admission(now, base)
        full = self.max_queued is not None and self._queued_rows + images > self.max_queued
        if self._queued_rows == 0 and self._running_rows == 0:
            # An idle model takes what its own estimate lets in, whatever it learned: refusing
            # there would leave it idle, and it would never learn again.
            margin_s = 0.0
        if full or (deadline is not None and now + base + margin_s > deadline):
            wait = max(1.0, self._queued_rows * per_image)
            raise Overloaded(self._queued_rows, images, self.max_queued, wait)
        return Admission(now, base)

    def _learn(self, admission: Admission) -> None:
        error = time.monotonic() - admission.at - admission.base_s
        self._error_mean_s += 0.2 * (error - self._error_mean_s)
        self._error_dev_s += 0.2 * (abs(error - self._error_mean_s) - self._error_dev_s)

    async def _forward_alone(self, batch: np.ndarray) -> np.ndarray:
        loop = asyncio.get_running_loop()
        out, seconds = await loop.run_in_executor(self._executor, self._timed_predict, batch)
        if self._on_batch:
            self._on_batch(len(batch), 1, seconds)
        return out

    def _timed_predict(self, batch: np.ndarray) -> tuple[np.ndarray, float]:
        t0 = time.perf_counter()
        out = self.predict(batch)
        return out, time.perf_counter() - t0

    def _report_queue(self) -> None:
        if self._on_queue:
            self._on_queue(self._queued_rows)

    async def _run(self) -> None:
        assert self._wakeup is not None
        loop = asyncio.get_running_loop()
        busy = False  # a forward pass ran since on_idle last did
        while True:
            if not self._pending:
                self._wakeup.clear()
                if busy and self._on_idle is not None:
                    try:
                        await asyncio.wait_for(self._wakeup.wait(), self.idle_after_s)
                    except asyncio.TimeoutError:  # not TimeoutError before 3.11
                        busy = False
                        with contextlib.suppress(Exception):
                            await loop.run_in_executor(self._executor, self._on_idle)
                    continue
                await self._wakeup.wait()
                continue
            # Wait for the batch to fill, up to max_wait after the oldest request arrived.
            deadline = self._pending[0].enqueued + self.max_wait_s
            while self._queued_rows < self.max_batch_size:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self._wakeup.clear()
                try:
                    await asyncio.wait_for(self._wakeup.wait(), remaining)
                except asyncio.TimeoutError:  # not TimeoutError before 3.11
                    break
            items = self._take_batch()
            if not items:  # every waiting request was cancelled
                continue
            inputs = items[0].batch if len(items) == 1 else np.concatenate([i.batch for i in items])
            self._running_rows, self._running_since = len(inputs), time.monotonic()
            try:
                out, seconds = await loop.run_in_executor(
                    self._executor, self._timed_predict, inputs
                )
            except Exception as exc:  # a failed forward fails its requests, not the loop
                for item in items:
                    if not item.future.done():
                        item.future.set_exception(exc)
                continue
            finally:
                self._running_rows = 0
            busy = True
            self._seconds_per_image = 0.8 * self._seconds_per_image + 0.2 * seconds / len(inputs)
            if self._on_batch:
                self._on_batch(len(inputs), len(items), seconds)
            start = 0
            for item in items:
                n = len(item.batch)
                if not item.future.done():  # the caller may have gone (cancelled)
                    item.future.set_result(out[start : start + n])
                start += n

    def _drop(self, items: list[_Item]) -> None:
        for item in items:
            if not item.future.done():
                item.future.cancel()
            if not item.future.cancelled():
                continue  # answered, failed, or dropped at its turn: out of the queue already
            try:
                self._pending.remove(item)
            except ValueError:  # already taken into a forward pass
                continue
            self._queued_rows -= len(item.batch)
        self._report_queue()

    def _take_batch(self) -> list[_Item]:
        """Pop whole requests, oldest first, while they fit in one forward pass."""
        items: list[_Item] = []
        rows = 0
        now = time.monotonic()
        while self._pending and rows + len(self._pending[0].batch) <= self.max_batch_size:
            item = self._pending.popleft()
            if item.future.cancelled():
                self._queued_rows -= len(item.batch)
                continue
            # Its answer would come after this pass: too late for its caller, drop it unrun.
            end = now + (rows + len(item.batch)) * self._seconds_per_image
            if item.deadline is not None and end > item.deadline:
                self._queued_rows -= len(item.batch)
                item.future.set_exception(DeadlineMissed(end - item.deadline))
                continue
            items.append(item)
            rows += len(item.batch)
        self._queued_rows -= rows
        self._report_queue()
        return items
