"""The robot-side library: HTTP clients, wire codecs and depth-to-occupancy mapping.

Imports numpy, httpx and opencv only (never torch or fastapi), so it runs on a robot. The HTTP
parts (``Client``, ``AsyncClient``, their answers and errors) load httpx on first use, so
the pure parts (``client.grid``, ``client.mapping``, ``client.wire``, ``client.detections``)
can be imported by code that never talks HTTP. ``client.ros2`` converts ROS 2 messages to these
types and back without importing ROS (docs/ros2.md).

A call that gets no usable answer raises ``ClientError``: ``ApiError`` when the server
answered with an error (its ``code``), ``TransportError`` when no answer came (the server
cannot be reached, the call ran out of time, the connection broke). docs/client.md says what
robot code should catch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from client.detections import Detection, detection_from_mask
from client.grid import FREE_THRESHOLD, OCCUPIED_THRESHOLD, UNKNOWN, OccupancyGrid
from client.wire import WireError, decode_grid, decode_image, encode_grid, encode_image

if TYPE_CHECKING:
    from client._client import AsyncClient, Client
    from client._models import ModelInfo, NextGoal, PlanResult, ValueResult
    from client._transport import retry_wait
    from client.errors import ApiError, ClientError, TransportError

#: Names served by the HTTP modules, imported when first asked for.
_LAZY = {
    "AsyncClient": "client._client",
    "Client": "client._client",
    "retry_wait": "client._transport",
    "ApiError": "client.errors",
    "ClientError": "client.errors",
    "TransportError": "client.errors",
    "ModelInfo": "client._models",
    "NextGoal": "client._models",
    "PlanResult": "client._models",
    "ValueResult": "client._models",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'client' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


__all__ = [
    "FREE_THRESHOLD",
    "OCCUPIED_THRESHOLD",
    "UNKNOWN",
    "ApiError",
    "AsyncClient",
    "Client",
    "ClientError",
    "Detection",
    "ModelInfo",
    "NextGoal",
    "OccupancyGrid",
    "PlanResult",
    "TransportError",
    "ValueResult",
    "WireError",
    "decode_grid",
    "decode_image",
    "detection_from_mask",
    "encode_grid",
    "encode_image",
    "retry_wait",
]
