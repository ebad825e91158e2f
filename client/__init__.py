"""The robot-side library: HTTP clients, wire codecs and depth-to-occupancy mapping.

Imports numpy, httpx and opencv only (never torch or fastapi), so it runs on a robot.
"""

from client._client import AsyncClient, Client
from client._errors import ApiError
from client._models import ModelInfo, NextGoal, PlanResult, ValueResult
from client.detections import Detection, detection_from_mask
from client.grid import FREE_THRESHOLD, OCCUPIED_THRESHOLD, UNKNOWN, OccupancyGrid
from client.wire import WireError, decode_grid, decode_image, encode_grid, encode_image

__all__ = [
    "FREE_THRESHOLD",
    "OCCUPIED_THRESHOLD",
    "UNKNOWN",
    "ApiError",
    "AsyncClient",
    "Client",
    "Detection",
    "ModelInfo",
    "NextGoal",
    "OccupancyGrid",
    "PlanResult",
    "ValueResult",
    "WireError",
    "decode_grid",
    "decode_image",
    "detection_from_mask",
    "encode_grid",
    "encode_image",
]
