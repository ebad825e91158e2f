"""A runtime name, ``auto`` included, to a started runtime and the reason it serves.

The one place that tells ``auto`` from a named runtime: the server's loader, the benchmarks and
the harness's tools all come here, so none of them works out ``auto`` by itself.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from service.inference.runtimes.auto import Selection, select_runtime
from service.inference.runtimes.base import ModelRuntime
from service.inference.runtimes.build import make_runtime
from service.inference.runtimes.names import AUTO
from service.model.checkpoint import ModelMetadata
from service.model.qnetwork import QNetwork

log = logging.getLogger("service")


@dataclass(frozen=True)
class RuntimeChoice:
    """A started runtime, the name it was asked for by, and, where that was ``auto``, what auto
    measured and why this one won (``selection``; None where the runtime was named)."""

    runtime: ModelRuntime
    asked: str
    selection: Selection | None = None

    @property
    def name(self) -> str:
        """The runtime that serves: ``asked``, or auto's choice."""
        return self.runtime.name


def choose_runtime(
    name: str, model: QNetwork, metadata: ModelMetadata, threads: int | None = None
) -> RuntimeChoice:
    """The runtime ``name`` asks for, started on model: one of ``names.RUNTIME_CHOICES``.

    ``auto`` measures the runtimes this CPU runs and serves the fastest that decides as fp32
    (:func:`~service.inference.runtimes.auto.select_runtime`, logged); any other name builds
    that runtime (:func:`~service.inference.runtimes.build.make_runtime`, whose errors it
    raises). Either way the runtime has run one warm-up pass, so the first request pays no
    lazy set-up.
    """
    if name != AUTO:
        return RuntimeChoice(make_runtime(name, model, metadata, threads), name)
    runtime, selection = select_runtime(model, metadata, threads)
    log.info(
        "runtime auto chose %s in %.1f s: %s", runtime.name, selection.seconds, selection.reason
    )
    return RuntimeChoice(runtime, name, selection)
