"""Shared route dependencies, as named ``Annotated`` aliases."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

from fastapi import Depends, Request

from client.vocabulary import CATEGORIES
from service.api.session_access import ChangeCache
from service.config import Settings
from service.errors import RouteError
from service.inference.value_model import ValueModel
from service.policy.calibration import StopDistances
from service.security import get_principal
from service.sessions import SessionStore
from service.telemetry import Metrics


@dataclass
class AppState:
    """What the routes share: settings, metrics, the session store, the categories sessions
    may search for (the served checkpoint's classes, known before its network has loaded), the
    model once it has loaded, and what was made of sessions (by change, see ``ChangeCache``)."""

    settings: Settings
    metrics: Metrics
    sessions: SessionStore
    stop_distances: StopDistances = field(default_factory=StopDistances)
    categories: tuple[str, ...] = CATEGORIES
    value_model: ValueModel | None = None
    load_error: str | None = None
    #: The live views drawn: whole views, maps and paths included.
    live_views: ChangeCache = field(default_factory=lambda: ChangeCache(64))
    #: The list's session summaries: a few small fields each.
    summaries: ChangeCache = field(default_factory=lambda: ChangeCache(4096))


def get_state(request: Request) -> AppState:
    return request.app.state.vlv


def get_settings(request: Request) -> Settings:
    return get_state(request).settings


def get_metrics(request: Request) -> Metrics:
    return get_state(request).metrics


def get_store(request: Request) -> SessionStore:
    return get_state(request).sessions


def get_value_model(request: Request) -> ValueModel:
    return require_value_model(get_state(request))


def require_value_model(state: AppState) -> ValueModel:
    """The loaded model, or 503 MODEL_NOT_READY."""
    if state.value_model is None:
        reason = state.load_error or "the model is still loading"
        raise RouteError(503, "MODEL_NOT_READY", f"the value model is not available: {reason}")
    return state.value_model


StateDep = Annotated[AppState, Depends(get_state)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
MetricsDep = Annotated[Metrics, Depends(get_metrics)]
ValueModelDep = Annotated[ValueModel, Depends(get_value_model)]
StoreDep = Annotated[SessionStore, Depends(get_store)]
#: The caller's principal (its API key's id, the sessions' owner); None while keys are off.
PrincipalDep = Annotated[str | None, Depends(get_principal)]
