"""The embedded simulator: procedural houses, a numpy raycaster and EmbeddedEnv (a NavEnv).

It is the default simulator where habitat-sim is absent; nothing here needs torch. The
raycaster is sim_runner.embedded.render.render (not re-exported here: the name would shadow
the module).
"""

from sim_runner.embedded.env import DEFAULT_HOUSES_PER_SPLIT, EmbeddedEnv
from sim_runner.embedded.house import (
    ROOM_TYPES,
    Door,
    House,
    HouseObject,
    Room,
    RoomLook,
    generate_house,
    split_seeds,
)

__all__ = [
    "DEFAULT_HOUSES_PER_SPLIT",
    "ROOM_TYPES",
    "Door",
    "EmbeddedEnv",
    "House",
    "HouseObject",
    "Room",
    "RoomLook",
    "generate_house",
    "split_seeds",
]
