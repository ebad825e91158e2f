"""Run episodes against one server: one (EpisodeRunner, in one environment), or many in this
process, in worker processes, or on Ray (run_episodes)."""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import sys
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

from tqdm import tqdm

from client import ApiError, Client, TransportError
from sim_runner.agent import AgentConfig, EpisodeController, EpisodeOver
from sim_runner.episodes import Episode
from sim_runner.metrics import EpisodeRecord
from sim_runner.nav_env import NavEnv

EnvFactory = Callable[[], NavEnv]
_DEFAULT_CONFIG = AgentConfig()


class EpisodeRunner:
    """Runs episodes in one environment against one server."""

    def __init__(self, env: NavEnv, client: Client, config: AgentConfig = _DEFAULT_CONFIG) -> None:
        self.env = env
        self.client = client
        self.config = config
        self.value_client = client
        if config.value_server:
            self.value_client = Client(
                config.value_server, timeout=120, image_format=config.image_format
            )

    def run(self, episode: Episode, seed: int = 0) -> EpisodeRecord:
        """One episode, deterministic for (episode, seed)."""
        ep = EpisodeController(
            self.env, self.client, self.config, episode, seed, value_client=self.value_client
        )
        cause: str | None
        try:
            ep.search()
            cause = "exhausted"
        except EpisodeOver as over:
            cause = over.cause
        except ApiError as exc:
            cause = f"server_error:{exc.code}"
        except TransportError as exc:  # the server went away: this episode fails, not the run
            cause = f"transport_error:{type(exc.__cause__).__name__}"
        return ep.record(cause)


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
    job: Job,
    episodes: Sequence[Episode],
    workers: int = 1,
    desc: str = "episodes",
    *,
    on_ray: bool = False,
    bar: tqdm | None = None,
) -> list[EpisodeRecord]:
    """Records in episode order; the same for any number of workers (per-episode seeds).

    on_ray: each episode is a task on the Ray cluster this process is connected to (see
    ray_session), at most `workers` of them in flight. bar: a progress bar over more than these
    episodes (a whole run's methods), which this call advances and labels `desc` but does not
    close; None: a bar of these episodes only.
    """
    own = bar is None
    bar = tqdm(total=len(episodes), unit="ep") if bar is None else bar
    bar.set_description(desc, refresh=False)
    bar.set_postfix_str("")  # the figures are this call's episodes': none yet
    done: dict[int, EpisodeRecord] = {}
    results = _ray_results(job, episodes, workers) if on_ray else _results(job, episodes, workers)
    try:
        for i, record in results:
            done[i] = record
            bar.update(1)
            bar.set_postfix(  # this call's episodes so far
                success=f"{sum(r.success for r in done.values()) / len(done):.2f}",
                spl=f"{sum(r.spl for r in done.values()) / len(done):.3f}",
            )
    finally:
        if own:
            bar.close()
    return [done[i] for i in range(len(episodes))]


def _results(
    job: Job, episodes: Sequence[Episode], workers: int
) -> Iterator[tuple[int, EpisodeRecord]]:
    """(index, record) in episode order."""
    if workers <= 1:
        global _worker
        _worker = None
        _init_worker(job)
        try:
            for i, e in enumerate(episodes):
                yield i, _run_one((job, e))
        finally:
            _close_worker()
        return
    # spawn, not fork: the parent holds threads (progress bar, HTTP pools) a fork would copy.
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        max_workers=workers, mp_context=context, initializer=_init_worker, initargs=(job,)
    ) as pool:
        # map keeps episode order whatever finishes first.
        yield from enumerate(pool.map(_run_one, [(job, e) for e in episodes], chunksize=1))


def _close_worker() -> None:
    global _worker
    if _worker is not None:
        runner, client = _worker
        runner.env.close()
        client.close()
        _worker = None


# --------------------------------------------------------------------------- Ray (optional)

#: How to install Ray (the project's optional extra `ray` is this requirement).
RAY_INSTALL = "pip install 'ray>=2.9', or from the repository root pip install -e '.[ray]'"
RAY_MISSING = f"--ray needs Ray, which is not installed here: {RAY_INSTALL}"
#: The --ray value that starts a private local Ray (Ray's own name for it).
LOCAL_RAY = "local"


def _import_ray() -> Any:
    # Ray would otherwise send usage statistics to anyscale.com.
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        import ray
    except ImportError as e:
        raise SystemExit(RAY_MISSING) from e
    return ray


@contextlib.contextmanager
def ray_session(address: str = LOCAL_RAY, num_cpus: int | None = None) -> Iterator[int]:
    """Connect to Ray for the duration; yields the cluster's CPU count.

    address: "local" starts a private Ray on loopback with num_cpus CPUs (None: this machine's
    cores), no dashboard; anything else is ray.init's address ("auto", "ray://host:10001",
    "host:6379"). A Ray this process was already connected to is used as it is and left
    running; otherwise the connection is shut down at the end (a local Ray with it).
    """
    ray = _import_ray()
    started = not ray.is_initialized()
    if started:
        # No runtime_env for one thread per task: Ray already sets OMP_NUM_THREADS=1 for a
        # 1-CPU task (the workers need no torch), and a runtime_env costs each worker ~1 s.
        options: dict[str, Any] = {"logging_level": logging.WARNING}
        if address == LOCAL_RAY:
            # Loopback only: no dashboard, no node address looked up on the network.
            options |= {"num_cpus": num_cpus, "include_dashboard": False}
            options |= {"_node_ip_address": "127.0.0.1"}
        ray.init(address=address, **options)
    try:
        yield int(ray.cluster_resources().get("CPU", 0))
    finally:
        if started:
            ray.shutdown()


#: In a Ray worker: which job its cached runner (_worker) belongs to.
_ray_job: str | None = None


def _ray_task(job_id: str, job: Job, episode: Episode) -> EpisodeRecord:
    """One episode in a Ray worker: the local workers' _run_one, its env and client kept for
    the worker's next episode of the same job (a worker process serves many jobs in turn)."""
    global _ray_job
    if _ray_job != job_id:
        _close_worker()
        _init_worker(job)
        _ray_job = job_id
    return _run_one((job, episode))


def _ray_results(
    job: Job, episodes: Sequence[Episode], workers: int
) -> Iterator[tuple[int, EpisodeRecord]]:
    """(index, record) as the tasks finish, at most max(workers, 1) in flight."""
    ray = _import_ray()
    task = ray.remote(num_cpus=1)(_ray_task)
    job_id, job_ref = uuid.uuid4().hex, ray.put(job)
    todo = list(enumerate(episodes))[::-1]
    pending: dict[Any, int] = {}
    try:
        while todo or pending:
            while todo and len(pending) < max(workers, 1):
                i, episode = todo.pop()
                pending[task.remote(job_id, job_ref, episode)] = i
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                yield pending.pop(ref), ray.get(ref)
    finally:
        for ref in pending:  # an error or an interrupt: stop what is still queued or running
            ray.cancel(ref)
        if pending:
            print(f"ray: cancelled {len(pending)} episodes", file=sys.stderr)
