"""Server settings: one pydantic-settings class, read from ``VLV_*`` environment variables."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from service.inference.runtimes.names import AUTO, RuntimeName
from service.sessions.store import MAX_LOCK_TIMEOUT_S, MAX_TTL_S


class Settings(BaseSettings):
    """Every knob of the server; each field is the environment variable ``VLV_<NAME>``."""

    model_config = SettingsConfigDict(env_prefix="VLV_", env_file=None, extra="ignore")

    host: str = Field("127.0.0.1", description="Interface to bind.")
    port: int = Field(8000, ge=0, le=65535, description="TCP port (0 picks a free one).")
    log_level: Literal["debug", "info", "warning", "error"] = "info"
    keep_alive_s: float = Field(
        75.0, gt=0, description="Idle keep-alive of client connections (uvicorn's default is 5 s)."
    )
    header_timeout_s: float = Field(
        10.0, gt=0, description="A request's line and headers must arrive within this (408)."
    )
    body_timeout_s: float = Field(
        60.0, gt=0, description="A request's body must arrive within this after its head (408)."
    )
    max_header_bytes: int = Field(
        16 * 1024,
        ge=1024,
        description="Largest request head, bytes (431 HEADERS_TOO_LARGE above it).",
    )
    max_connections: int = Field(
        512, ge=1, description="Open client connections, at most; more get 503 OVERLOADED."
    )

    checkpoint: Path | None = Field(
        None,
        description="Q-network checkpoint; unset: the shipped default model "
        "(service/model/default/vlv-qnet.pt).",
    )
    untrained: bool = Field(
        False, description="Serve an explicitly untrained network instead of any checkpoint."
    )
    untrained_input_size: int = Field(
        128, ge=32, le=512, description="Input side of the untrained model (no checkpoint)."
    )
    runtime: RuntimeName = Field(
        AUTO,
        description="Model runtime: 'auto' measures those this CPU runs at start-up and serves "
        "the fastest whose values agree with fp32 (a few seconds more to start); or name one.",
    )
    torch_threads: int | None = Field(None, ge=1, description="Intra-op threads (torch's default).")

    batching: bool = Field(True, description="Share forward passes between concurrent requests.")
    max_batch_size: int = Field(64, ge=1, le=1024, description="Images per forward pass, at most.")
    max_wait_ms: float = Field(
        5.0, ge=0, le=1000, description="How long a forward pass waits to fill up."
    )

    session_ttl_s: float = Field(
        3600.0,
        gt=0,
        le=MAX_TTL_S,
        allow_inf_nan=False,
        description="Idle time after which a session is forgotten (at most a year).",
    )
    max_sessions: int = Field(
        1000, ge=1, description="Open sessions, at most (the least recently used is evicted)."
    )
    session_store: str = Field(
        "memory",
        description="Where sessions live: 'memory' (this process only) or a redis://, rediss:// "
        "or unix:// URL of a Redis that several replicas share.",
    )
    session_key_prefix: str = Field(
        "vlv:", min_length=1, description="Prefix of every key the server writes in Redis."
    )
    session_lock_timeout_s: float = Field(
        30.0,
        gt=0,
        le=MAX_LOCK_TIMEOUT_S,
        allow_inf_nan=False,
        description="Lease of a session lock in Redis: a holder that died (SIGKILL) frees it "
        "after this long (at most an hour).",
    )

    api_keys: str | None = Field(
        None,
        description="Comma-separated bearer tokens; set, every /v1 request needs one "
        "(Authorization: Bearer <key>) and a session belongs to the key that made it.",
    )
    api_keys_file: Path | None = Field(
        None, description="A file of bearer tokens, one per line (# comments); adds to api_keys."
    )
    list_sessions_without_keys: bool = Field(
        False,
        description="Answer GET /v1/sessions while API keys are off: it lists every session, "
        "and without keys a session's id is its only credential; off: 403 LISTING_DISABLED.",
    )
    max_sessions_per_key: int = Field(
        100,
        ge=1,
        description="Open sessions per API key, at most (429 above it); without keys there is no "
        "such cap: max_sessions, with LRU eviction, bounds the store.",
    )
    stop_distances: Path | None = Field(
        None,
        description="Policy Stop's calibrated stop distances, JSON {method: {category: metres}} "
        "(sim_runner calibrate writes it); unset: the stop_distances.json beside the served "
        "checkpoint, else the defaults.",
    )
    max_nodes_per_session: int = Field(
        500, ge=1, description="Topological-graph nodes (panoramas) per session, at most."
    )
    cors_origins: str = Field(
        "", description="Comma-separated origins allowed by CORS ('*' for any); empty: none."
    )

    log_format: Literal["text", "json"] = Field(
        "text", description="Log lines as text or as one JSON object per line."
    )
    request_id_header: str = Field(
        "X-Request-ID", description="Header echoing the request id (the client's, or a fresh one)."
    )
    shutdown_grace_s: float = Field(
        10.0, gt=0, description="On SIGTERM, how long in-flight requests get to finish."
    )

    max_images: int = Field(64, ge=1, le=4096, description="Images per /v1/value request, at most.")
    max_queued_images: int = Field(
        256,
        ge=1,
        description="Images waiting for the model, at most; more is 503 OVERLOADED (Retry-After).",
    )
    max_image_side: int = Field(2048, ge=16, description="Largest image width or height, pixels.")
    max_request_pixels: int = Field(
        16 * 1024 * 1024,
        ge=1,
        description="Pixels of all the images of one request together, at most (64 of 512x512).",
    )
    max_grid_cells: int = Field(
        2048 * 2048, ge=1, description="Largest occupancy grid (rows x columns)."
    )
    max_body_bytes: int = Field(
        32 * 1024 * 1024, ge=1024, description="Largest request body (413 above it)."
    )
