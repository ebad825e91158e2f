"""Run many episodes against one server, in this process or in worker processes."""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

from tqdm import tqdm

from client import Client
from sim_runner.agent import AgentConfig, EpisodeRunner
from sim_runner.env import NavEnv
from sim_runner.episodes import Episode
from sim_runner.metrics import EpisodeRecord

EnvFactory = Callable[[], NavEnv]


@dataclass(frozen=True)
class Job:
    """What every worker needs to run episodes: how to build its env, where the server is."""

    make_env: EnvFactory
    server_url: str
    config: AgentConfig
    seed: int


_worker: tuple[EpisodeRunner, Client] | None = None


def _init_worker(job: Job) -> None:
    global _worker
    # One thread per worker process: the workers are the parallelism.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    client = Client(job.server_url, timeout=120, image_format=job.config.image_format)
    _worker = (EpisodeRunner(job.make_env(), client, job.config), client)


def _run_one(args: tuple[Job, Episode]) -> EpisodeRecord:
    job, episode = args
    if _worker is None:
        _init_worker(job)
    assert _worker is not None
    return _worker[0].run(episode, job.seed)


def run_episodes(
    job: Job, episodes: Sequence[Episode], workers: int = 1, desc: str = "episodes"
) -> list[EpisodeRecord]:
    """Records in episode order; the same for any number of workers (per-episode seeds)."""
    bar = tqdm(total=len(episodes), desc=desc, unit="ep")
    records: list[EpisodeRecord] = []
    try:
        for record in _results(job, episodes, workers):
            records.append(record)
            bar.update(1)
            bar.set_postfix(
                success=f"{sum(r.success for r in records) / len(records):.2f}",
                spl=f"{sum(r.spl for r in records) / len(records):.3f}",
            )
    finally:
        bar.close()
    return records


def _results(job: Job, episodes: Sequence[Episode], workers: int) -> Iterator[EpisodeRecord]:
    if workers <= 1:
        global _worker
        _worker = None
        _init_worker(job)
        try:
            for e in episodes:
                yield _run_one((job, e))
        finally:
            _close_worker()
        return
    # spawn, not fork: the parent holds threads (progress bar, HTTP pools) a fork would copy.
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        max_workers=workers, mp_context=context, initializer=_init_worker, initargs=(job,)
    ) as pool:
        # map keeps episode order whatever finishes first.
        yield from pool.map(_run_one, [(job, e) for e in episodes], chunksize=1)


def _close_worker() -> None:
    global _worker
    if _worker is not None:
        runner, client = _worker
        runner.env.close()
        client.close()
        _worker = None
