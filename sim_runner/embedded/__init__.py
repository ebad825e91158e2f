"""The embedded simulator: procedural houses, a numpy raycaster and EmbeddedEnv (a NavEnv).

It is the default simulator where habitat-sim is absent; nothing here needs torch. The
raycaster is sim_runner.embedded.render.render (not re-exported here: the name would shadow
the module). The houses come in three worlds (WORLDS, sim_runner.embedded.looks): "classic",
the default, where each room type has its own paint; "contents", where rooms are told by their
furniture and furniture by its shape and texture; and "spare", the contents world's looks with
rooms whose type does not promise their target (sim_runner.embedded.spare).
"""

from sim_runner.embedded.generate import generate_house
from sim_runner.embedded.house import ROOM_TYPES, Door, House, HouseObject, Room, split_seeds
from sim_runner.embedded.looks import DEFAULT_WORLD, WORLDS, RoomLook
from sim_runner.embedded.simulator import DEFAULT_HOUSES_PER_SPLIT, EmbeddedEnv

__all__ = [
    "DEFAULT_HOUSES_PER_SPLIT",
    "DEFAULT_WORLD",
    "ROOM_TYPES",
    "WORLDS",
    "Door",
    "EmbeddedEnv",
    "House",
    "HouseObject",
    "Room",
    "RoomLook",
    "generate_house",
    "split_seeds",
]
