"""The dynamic batcher: order, merging, limits, waiting, and failure isolation."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable

import numpy as np
import pytest

from service.inference.batching import DeadlineMissed, DynamicBatcher, Overloaded


class Recorder:
    """A predict function that returns row sums and records each call's batch size (when the
    call starts) and when it ended. With a gate, each call waits for the gate to open: a test
    holds a forward pass for as long as it needs, instead of sleeping past it."""

    def __init__(
        self,
        delay_s: float = 0.0,
        fail_on: int | None = None,
        gate: threading.Event | None = None,
    ) -> None:
        self.sizes: list[int] = []
        self.ended: list[float] = []
        self.threads: set[str] = set()
        self.delay_s = delay_s
        self.fail_on = fail_on
        self.gate = gate

    def __call__(self, batch: np.ndarray) -> np.ndarray:
        self.sizes.append(len(batch))
        self.threads.add(threading.current_thread().name)
        if self.gate is not None:
            assert self.gate.wait(timeout=30), "the test never opened the gate"
        if self.delay_s:
            time.sleep(self.delay_s)
        self.ended.append(time.monotonic())
        if self.fail_on is not None and (batch == self.fail_on).any():
            raise RuntimeError("forward failed")
        return batch.sum(axis=1, keepdims=True) * 2.0


def run(coro):
    return asyncio.run(coro)


async def until(what: str, condition: Callable[[], bool], timeout_s: float = 10.0) -> None:
    """Poll `condition` (every millisecond) until it holds; fail naming `what` after timeout_s."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"{what}: not within {timeout_s} s"
        await asyncio.sleep(0.001)


def test_concurrent_submits_are_merged_and_answered_in_order() -> None:
    rec = Recorder(delay_s=0.01)

    async def main() -> list[np.ndarray]:
        b = DynamicBatcher(rec, max_batch_size=64, max_wait_s=0.02)
        await b.start()
        inputs = [np.full((1 + i % 3, 4), float(i), np.float32) for i in range(40)]
        outs = await asyncio.gather(*(b.submit(x) for x in inputs))
        await b.stop()
        for x, out in zip(inputs, outs, strict=True):
            np.testing.assert_array_equal(out, x.sum(axis=1, keepdims=True) * 2.0)
        return outs

    run(main())
    assert sum(rec.sizes) == sum(1 + i % 3 for i in range(40))
    assert len(rec.sizes) < 10, rec.sizes  # merged, not one call per request
    assert len(rec.threads) == 1  # one forward worker thread


def test_max_batch_size_is_never_exceeded_and_large_requests_are_split() -> None:
    rec = Recorder()

    async def main() -> np.ndarray:
        b = DynamicBatcher(rec, max_batch_size=8, max_wait_s=0.01)
        await b.start()
        big = np.arange(21 * 2, dtype=np.float32).reshape(21, 2)
        small = [np.ones((3, 2), np.float32) for _ in range(5)]
        out, *_ = await asyncio.gather(b.submit(big), *(b.submit(s) for s in small))
        await b.stop()
        return out, big

    out, big = run(main())
    np.testing.assert_array_equal(out, big.sum(axis=1, keepdims=True) * 2.0)
    assert max(rec.sizes) <= 8
    assert sum(rec.sizes) == 21 + 15


def test_a_lone_request_waits_at_most_about_max_wait() -> None:
    rec = Recorder()

    async def main() -> float:
        b = DynamicBatcher(rec, max_batch_size=64, max_wait_s=0.05)
        await b.start()
        t0 = time.perf_counter()
        await b.submit(np.ones((1, 2), np.float32))
        elapsed = time.perf_counter() - t0
        await b.stop()
        return elapsed

    elapsed = run(main())
    assert 0.04 <= elapsed < 0.5


def test_a_full_batch_does_not_wait() -> None:
    rec = Recorder()

    async def main() -> float:
        b = DynamicBatcher(rec, max_batch_size=4, max_wait_s=5.0)
        await b.start()
        t0 = time.perf_counter()
        await b.submit(np.ones((4, 2), np.float32))
        elapsed = time.perf_counter() - t0
        await b.stop()
        return elapsed

    assert run(main()) < 1.0


def test_disabled_runs_one_forward_per_request() -> None:
    rec = Recorder(delay_s=0.005)

    async def main() -> None:
        b = DynamicBatcher(rec, max_batch_size=64, max_wait_s=0.02, enabled=False)
        await b.start()
        await asyncio.gather(*(b.submit(np.ones((2, 3), np.float32)) for _ in range(10)))
        await b.stop()

    run(main())
    assert rec.sizes == [2] * 10


def test_a_failed_forward_fails_its_requests_and_the_loop_goes_on() -> None:
    rec = Recorder(fail_on=-1)

    async def main() -> None:
        b = DynamicBatcher(rec, max_batch_size=4, max_wait_s=0.0)
        await b.start()
        with pytest.raises(RuntimeError, match="forward failed"):
            await b.submit(np.full((1, 2), -1.0, np.float32))
        out = await b.submit(np.ones((1, 2), np.float32))
        np.testing.assert_array_equal(out, [[4.0]])
        await b.stop()

    run(main())


def test_batch_callback_reports_sizes() -> None:
    seen: list[tuple[int, int]] = []
    rec = Recorder(delay_s=0.01)

    async def main() -> None:
        b = DynamicBatcher(
            rec, max_batch_size=32, max_wait_s=0.02, on_batch=lambda n, r, s: seen.append((n, r))
        )
        await b.start()
        await asyncio.gather(*(b.submit(np.ones((2, 2), np.float32)) for _ in range(6)))
        await b.stop()

    run(main())
    assert sum(n for n, _ in seen) == 12
    assert sum(r for _, r in seen) == 6


def test_submit_before_start_is_an_error() -> None:
    b = DynamicBatcher(Recorder())
    with pytest.raises(RuntimeError, match="start"):
        run(b.submit(np.ones((1, 1), np.float32)))


def test_on_idle_runs_once_per_idle_spell_on_the_worker_thread() -> None:
    rec = Recorder()
    idle: list[tuple[float, str]] = []

    async def main() -> None:
        b = DynamicBatcher(
            rec,
            max_wait_s=0.001,
            on_idle=lambda: idle.append((time.monotonic(), threading.current_thread().name)),
            idle_after_s=0.1,
        )
        await b.start()
        await asyncio.sleep(0.3)  # waiting longer only gives it more chances to be wrong
        assert idle == []  # never before a first forward pass
        await b.submit(np.ones((2, 3), np.float32))
        await until("the first idle call", lambda: len(idle) == 1)
        # Not before idle_after_s of idleness: the pass's own end is the reference, so a slow
        # machine can only make the gap longer.
        assert idle[0][0] - rec.ended[0] >= 0.1
        await asyncio.sleep(0.4)  # four more idle_after_s
        assert len(idle) == 1  # once per idle spell, not every idle_after_s
        await b.submit(np.ones((1, 3), np.float32))  # busy again: one more after it
        await until("the second idle call", lambda: len(idle) == 2)
        assert idle[1][0] - rec.ended[1] >= 0.1
        await b.stop()

    run(main())
    assert len(idle) == 2
    assert {name for _, name in idle} == rec.threads  # the forward thread, not the event loop


def test_release_memory_runs_where_glibc_is() -> None:
    from service.memory import _malloc_trim, release_memory

    assert isinstance(release_memory(), bool)
    if _malloc_trim() is None:
        pytest.skip("this C library has no malloc_trim (not glibc)")
    # 64 MiB in blocks under the mmap threshold (heap, not mmap), freed: something to give back.
    junk = [bytearray(1 << 16) for _ in range(1024)]
    del junk
    assert release_memory() is True


def test_a_full_queue_refuses_at_once_and_says_when_to_retry() -> None:
    rec = Recorder(delay_s=0.05)
    depths: list[int] = []

    async def body() -> tuple[int, float]:
        b = DynamicBatcher(
            rec, max_batch_size=4, max_wait_s=0.0, max_queued=6, on_queue=depths.append
        )
        await b.start()
        running = asyncio.ensure_future(b.submit(np.ones((4, 2), np.float32)))  # taken at once
        await asyncio.sleep(0.01)
        waiting = asyncio.ensure_future(b.submit(np.ones((4, 2), np.float32)))
        await asyncio.sleep(0)
        with pytest.raises(Overloaded) as err:
            await b.submit(np.ones((3, 2), np.float32))  # 4 queued + 3 > 6
        await asyncio.gather(running, waiting)
        await b.stop()
        return err.value.queued, err.value.retry_after_s

    queued, retry = run(body())
    assert queued == 4 and retry >= 1.0
    assert max(depths) <= 6


def test_a_caller_that_leaves_takes_its_images_out_of_the_queue() -> None:
    gate = threading.Event()
    rec = Recorder(gate=gate)
    depths: list[int] = []

    async def body() -> None:
        b = DynamicBatcher(rec, max_batch_size=2, max_wait_s=0.0, on_queue=depths.append)
        await b.start()
        first = asyncio.ensure_future(b.submit(np.ones((2, 2), np.float32)))
        await until("the first request's pass", lambda: rec.sizes == [2])  # held at the gate
        gone = asyncio.ensure_future(b.submit(np.full((6, 2), 7.0, np.float32)))
        await until("the second request queued", lambda: depths and depths[-1] == 6)
        gone.cancel()
        await until("the queue emptied", lambda: depths[-1] == 0)  # its chunks left unrun
        gate.set()
        await first
        await b.stop()  # stop finishes queued work: chunks left behind would run now

    run(body())
    assert rec.sizes == [2]  # only the first request ever ran


def test_admission_counts_the_forward_pass_already_running() -> None:
    rec = Recorder(delay_s=0.2)

    async def body() -> bool:
        b = DynamicBatcher(rec, max_batch_size=4, max_wait_s=0.0, max_queued=64)
        await b.start()
        await b.submit(np.ones((4, 2), np.float32))  # learns about 0.05 s per image
        running = asyncio.ensure_future(b.submit(np.ones((4, 2), np.float32)))
        await asyncio.sleep(0.02)  # taken into a pass: nothing is queued, 0.18 s are left
        try:
            b.admit(1, time.monotonic() + 0.12)
            refused_while_running = False
        except Overloaded:
            refused_while_running = True
        await running
        b.admit(1, time.monotonic() + 0.12)  # idle again: one image fits
        await b.stop()
        return refused_while_running

    assert run(body()) is True


def test_admission_learns_how_much_longer_requests_take_than_the_queue_alone() -> None:
    """Callers that spend 0.2 s between admission and submit (decoding, say) teach the batcher
    to refuse, while the model is busy, a deadline the queue's own estimate would meet; an
    idle model still takes it (or it would stay idle and never learn again)."""
    rec = Recorder(delay_s=0.05)

    async def admitted(b: DynamicBatcher, deadline_in_s: float) -> bool:
        try:
            b.admit(1, time.monotonic() + deadline_in_s)
            return True
        except Overloaded:
            return False

    async def body() -> list[tuple[bool, bool]]:
        fresh = DynamicBatcher(rec, max_batch_size=4, max_wait_s=0.0)
        taught = DynamicBatcher(rec, max_batch_size=4, max_wait_s=0.0)
        for b in (fresh, taught):
            await b.start()
            await b.submit(np.ones((1, 2), np.float32))  # about 0.05 s per image
        for _ in range(8):
            admission = taught.admit(1)
            await asyncio.sleep(0.2)  # the caller's own work before submitting
            await taught.submit(np.ones((1, 2), np.float32), admission=admission)
        outcome = []
        for b in (fresh, taught):
            idle = await admitted(b, 0.15)
            calls = len(rec.sizes)
            running = asyncio.ensure_future(b.submit(np.ones((1, 2), np.float32)))
            # In its pass (about 0.05 s left at most), then 0.05 s for one more.
            await until("the pass started", lambda calls=calls: len(rec.sizes) > calls)
            outcome.append((idle, await admitted(b, 0.15)))
            await running
            await b.stop()
        return outcome

    assert run(body()) == [(True, True), (True, False)]


def test_a_request_whose_deadline_would_pass_in_its_pass_is_dropped_unrun() -> None:
    """Admitted on the estimate, then the pass ahead of it runs long: at its turn its answer
    would come too late, so it is dropped rather than computed for nobody."""
    sizes: list[int] = []
    delays = iter([0.02, 0.3, 0.02])

    def predict(batch: np.ndarray) -> np.ndarray:
        sizes.append(len(batch))
        time.sleep(next(delays))
        return batch

    async def body() -> float:
        b = DynamicBatcher(predict, max_batch_size=4, max_wait_s=0.0)
        await b.start()
        await b.submit(np.ones((4, 2), np.float32))  # learns a fast pass
        running = asyncio.ensure_future(b.submit(np.ones((4, 2), np.float32)))  # a slow one
        await asyncio.sleep(0.01)
        late = asyncio.ensure_future(b.submit(np.ones((4, 2), np.float32), time.monotonic() + 0.1))
        with pytest.raises(DeadlineMissed) as err:
            await late
        await running
        await b.submit(np.ones((4, 2), np.float32))  # the batcher goes on
        await b.stop()
        return err.value.late_s

    assert run(body()) > 0
    assert sizes == [4, 4, 4]  # the late request never ran
