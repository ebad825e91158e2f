"""The agent's maps and server sessions, one per floor of a scene with several storeys.

The server's session holds one graph over 2-D poses ((x, y, heading) in next_goal) and plans on
one 2-D map: nodes of two floors at the same (x, y) would be one place to it, and the floors'
obstacles one map. So the agent keeps, per floor, its own occupancy map and its own server
session, and uses the ones of the floor it stands on (the floor nearest its height, among the
simulator's ``floor_heights()``); a level change switches to the new floor's map and session
(made on first arrival) and keeps the other floor's, neither overwritten nor merged. A simulator
without ``floor_heights`` (the embedded one) has one floor.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence
from typing import Any

from client import ApiError
from client.mapping import OccupancyMapper
from sim_runner.habitat_floors import floor_index


class FloorMaps:
    """One OccupancyMapper per floor; ``mapper`` is the current floor's.

    heights: the floors' heights (m, the simulator's frame; [] for one floor); new_map(xy): a
    fresh map centred at world xy, made when the agent first stands on a floor.
    """

    def __init__(
        self,
        heights: Sequence[float],
        new_map: Callable[[tuple[float, float]], OccupancyMapper],
    ) -> None:
        self.heights = tuple(float(h) for h in heights)
        self._new_map = new_map
        self.maps: dict[int, OccupancyMapper] = {}
        self.current = -1

    def select(self, height_m: float | None, xy: tuple[float, float]) -> bool:
        """Make the floor nearest height_m current (its map made, centred at xy, if new);
        whether the floor changed."""
        floor = floor_index(self.heights, height_m)
        changed = floor != self.current
        if floor not in self.maps:
            self.maps[floor] = self._new_map(xy)
        self.current = floor
        return changed

    @property
    def mapper(self) -> OccupancyMapper:
        if self.current not in self.maps:
            raise RuntimeError("no floor selected: call select(height, xy) first")
        return self.maps[self.current]


class FloorSessions:
    """One server session per floor, created on first use by create(); delete_all() ends them."""

    def __init__(self, create: Callable[[], str], delete: Callable[[str], Any]) -> None:
        self._create, self._delete = create, delete
        self.by_floor: dict[int, str] = {}

    def session(self, floor: int) -> tuple[str, bool]:
        """The floor's session id, and whether it was made now."""
        if floor in self.by_floor:
            return self.by_floor[floor], False
        self.by_floor[floor] = self._create()
        return self.by_floor[floor], True

    def delete_all(self) -> None:
        """End every floor's session (one already gone is no error)."""
        for sid in self.by_floor.values():
            with contextlib.suppress(ApiError):
                self._delete(sid)
