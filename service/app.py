"""The FastAPI application: ``create_app(settings)``."""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager, suppress

from fastapi import Depends, FastAPI

from service import __version__
from service.api.deps import AppState
from service.api.docs_page import install_docs
from service.api.openapi import install_openapi
from service.api.routes import health, model, plan, value, view
from service.api.routes import sessions as sessions_routes
from service.api.routes.view import install_view
from service.config import Settings
from service.errors import install_error_handlers
from service.inference.value_model import build_value_model
from service.middleware import install_middleware
from service.model.loading import served_checkpoint, served_classes
from service.policy.calibration import served_stop_distances
from service.security import BEARER, KeyRing
from service.sessions.factory import open_store, probe_store, shown
from service.sessions.store import SessionStore
from service.telemetry import Metrics

log = logging.getLogger("service")


def create_app(settings: Settings | None = None) -> FastAPI:
    """The server's app; the model loads in the background and /readyz says when it is in.

    Raises ``ValueError`` for unusable settings (API keys, session store, stop distances)
    before serving.
    """
    settings = settings or Settings()
    keys = KeyRing.from_settings(settings)
    if keys.enabled and len(keys) * settings.max_sessions_per_key > settings.max_sessions:
        # Eviction is least-recently-used over all keys: one busy key could push out the
        # sessions of the others before reaching its own cap.
        log.warning(
            "%d API keys x VLV_MAX_SESSIONS_PER_KEY=%d exceeds VLV_MAX_SESSIONS=%d: one key's "
            "new sessions can evict other keys' idle ones",
            len(keys),
            settings.max_sessions_per_key,
            settings.max_sessions,
        )
    checkpoint = served_checkpoint(settings.checkpoint, settings.untrained)
    categories = served_classes(settings.checkpoint, settings.untrained)
    stop_distances = served_stop_distances(checkpoint, settings.stop_distances, categories)
    sessions = open_store(settings)
    state = AppState(
        settings=settings,
        metrics=Metrics(),
        sessions=sessions,
        stop_distances=stop_distances,
        categories=categories,
    )

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        tasks = [
            asyncio.create_task(_load_model(state), name="load-model"),
            asyncio.create_task(_probe_store(settings, sessions), name="probe-store"),
        ]
        try:
            yield
        finally:
            for task in tasks:
                task.cancel()
                with suppress(asyncio.CancelledError, Exception):
                    await task
            if state.value_model is not None:
                await state.value_model.batcher.stop()
            await sessions.close()

    app = FastAPI(
        title="VLV semantic navigation",
        version=__version__,
        summary="Value scoring, topological high-level policy and FMM planning for ObjectGoal.",
        lifespan=lifespan,
        docs_url=None,  # install_docs serves it, from local assets
        redoc_url=None,  # ReDoc loads from a CDN, and /docs says the same
    )
    app.state.vlv = state
    install_error_handlers(app)
    install_openapi(app)
    install_docs(app)
    app.include_router(health.router)
    # The bearer scheme enters the OpenAPI document only while keys are on; ApiKeyAuth enforces.
    v1_dependencies = [Depends(BEARER)] if keys.enabled else []
    routers = (
        model.router,
        value.router,
        plan.router,
        sessions_routes.router,
        sessions_routes.listing,
        view.router,
    )
    for router in routers:
        app.include_router(router, dependencies=v1_dependencies)
    install_view(app)
    install_middleware(app, settings, keys, state.metrics)
    return app


async def _probe_store(settings: Settings, store: SessionStore) -> None:
    """One line at start-up: the session store answers, or why it does not (the server serves
    anyway: a Redis may come up after it)."""
    where = shown(settings.session_store.strip())
    problem = await probe_store(store, health.STORE_PING_S)  # as long as /readyz waits
    if problem is None:
        log.info("session store %s answers", where)
    else:
        log.warning(
            "session store %s does not answer at start-up (%s): /readyz and the session "
            "routes answer 503 until it does",
            where,
            problem,
        )


async def _load_model(state: AppState) -> None:
    t0 = time.perf_counter()
    settings = state.settings
    log.info(
        "loading the model (%s, runtime %s); /readyz answers 503 until it is ready",
        "untrained" if settings.untrained else settings.checkpoint or "the shipped default model",
        settings.runtime,
    )
    try:
        value_model = await asyncio.to_thread(build_value_model, state.settings, state.metrics)
    except Exception as exc:
        state.load_error = f"{type(exc).__name__}: {exc}"
        log.error("model failed to load: %s", state.load_error)
        return
    await value_model.batcher.start()
    state.categories = value_model.metadata.classes  # the file's, read again with its weights
    state.value_model = value_model
    state.metrics.model_ready.set(1)
    selection = value_model.selection
    log.info(
        "model ready in %.2f s: %s, input %s, runtime %s%s",
        time.perf_counter() - t0,
        value_model.checkpoint,
        value_model.metadata.input_size,
        value_model.runtime.name,
        f" (auto: {selection.reason})" if selection is not None else "",
    )
