"""habitat_sim.agent of the test double: habitat-sim 0.3.x's agent records and Agent.

Constructors as the real attrs classes have them: ``ActuationSpec(amount, constraint=None)``,
``ActionSpec(name, actuation=None)``, ``AgentConfiguration(height=1.5, radius=0.1,
sensor_specifications=[], action_space=<move_forward 0.25, turns 10>, body_type="cylinder")``,
``AgentState(position=zeros(3), rotation=quaternion(1, 0, 0, 0), sensor_states={})`` with the
real validators (a finite position, a unit rotation).

``Agent.get_state()`` returns the rotation as a quaternion (numpy-quaternion's type, here
habitat_sim._quaternion); ``set_state`` accepts that or ``[x, y, z, w]`` coefficients, which it
converts in place with ``quat_from_coeffs`` as the real one does. ``Agent.act`` applies the body
actions as habitat-sim's default controls: ``move_forward`` along the body's local -z, the turns
about its local +y (``turn_left`` positive), then the simulator's step filter; it reports a
collision when the filter shortened the move (squared distances, EPS 1e-5, as ObjectControls).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from habitat_sim._quaternion import quaternion
from habitat_sim._records import Record
from habitat_sim.utils.common import quat_from_angle_axis, quat_from_coeffs, quat_rotate_vector

#: ObjectControls' tolerance on the squared distance moved (controls/object_controls.py).
_EPS = 1e-5
_BODY_ACTIONS = ("move_forward", "move_backward", "turn_left", "turn_right")


class ActuationSpec(Record):
    __slots__ = ("amount", "constraint")

    def __init__(self, amount: float, constraint: float | None = None) -> None:
        self.amount, self.constraint = amount, constraint


class ActionSpec(Record):
    __slots__ = ("actuation", "name")

    def __init__(self, name: str, actuation: ActuationSpec | None = None) -> None:
        self.name, self.actuation = name, actuation


def _default_action_space() -> dict[str, ActionSpec]:
    return {
        "move_forward": ActionSpec("move_forward", ActuationSpec(amount=0.25)),
        "turn_left": ActionSpec("turn_left", ActuationSpec(amount=10.0)),
        "turn_right": ActionSpec("turn_right", ActuationSpec(amount=10.0)),
    }


class AgentConfiguration(Record):
    __slots__ = ("action_space", "body_type", "height", "radius", "sensor_specifications")

    def __init__(
        self,
        height: float = 1.5,
        radius: float = 0.1,
        sensor_specifications: list[Any] | None = None,
        action_space: dict[Any, ActionSpec] | None = None,
        body_type: str = "cylinder",
    ) -> None:
        self.height, self.radius, self.body_type = height, radius, body_type
        self.sensor_specifications = [] if sensor_specifications is None else sensor_specifications
        self.action_space = _default_action_space() if action_space is None else action_space


def _validate(state: AgentState) -> None:
    """The real AgentState's attrs validators (all_is_finite, is_unit_length, tol 1e-4)."""
    if not np.all(np.isfinite(np.asarray(state.position, dtype=np.float64))):
        raise ValueError(f"{state.position} contains non-finite values (AgentState.position)")
    r = state.rotation
    if isinstance(r, quaternion):
        norm = r.norm()
    else:
        coeffs = np.asarray(r, dtype=np.float64)
        assert coeffs.ndim == 1
        norm = float(np.linalg.norm(coeffs))
    if not np.isclose(norm, 1.0, rtol=1e-4, atol=0):
        raise ValueError(f"{r} is not a unit length rotation (AgentState.rotation)")


class AgentState(Record):
    __slots__ = ("position", "rotation", "sensor_states")

    def __init__(
        self,
        position: Any = None,
        rotation: Any = None,
        sensor_states: dict[str, Any] | None = None,
    ) -> None:
        self.position = np.zeros(3) if position is None else position
        self.rotation = quaternion(1, 0, 0, 0) if rotation is None else rotation
        self.sensor_states = {} if sensor_states is None else sensor_states
        _validate(self)


class Agent(Record):
    """The agent body: a position (float32, as magnum's Vector3) and a quaternion rotation."""

    __slots__ = ("_position", "_rotation", "_step_filter", "agent_config", "initial_state")

    def __init__(
        self, agent_config: AgentConfiguration, step_filter: Callable[[Any, Any], Any]
    ) -> None:
        self.agent_config = agent_config
        self.initial_state: AgentState | None = None
        self._step_filter = step_filter
        self._position = np.zeros(3, np.float32)
        self._rotation = quaternion(1, 0, 0, 0)

    def get_state(self) -> AgentState:
        return AgentState(self._position.copy(), quaternion(*self._rotation.components))

    def set_state(
        self,
        state: AgentState,
        reset_sensors: bool = True,
        infer_sensor_states: bool = True,
        is_initial: bool = False,
    ) -> None:
        _validate(state)
        if not isinstance(state.rotation, quaternion):
            state.rotation = quat_from_coeffs(state.rotation)
        self._position = np.asarray(state.position, dtype=np.float32).reshape(3).copy()
        self._rotation = quaternion(*state.rotation.components)
        if is_initial:
            self.initial_state = state

    @property
    def state(self) -> AgentState:
        return self.get_state()

    @state.setter
    def state(self, new_state: AgentState) -> None:
        self.set_state(new_state)

    def act(self, action_id: Any) -> bool:
        """Take an action of agent_config.action_space; whether it collided."""
        assert action_id in self.agent_config.action_space, f"No action {action_id} in action space"
        action = self.agent_config.action_space[action_id]
        assert action.name in _BODY_ACTIONS, f"No move_fn for action '{action.name}'"
        amount = float(action.actuation.amount)
        if action.name in ("turn_left", "turn_right"):
            sign = 1.0 if action.name == "turn_left" else -1.0
            turn = quat_from_angle_axis(sign * math.radians(amount), np.array([0.0, 1.0, 0.0]))
            self._rotation = (self._rotation * turn).normalized()
            return False
        local = np.array([0.0, 0.0, -amount if action.name == "move_forward" else amount])
        start = self._position.astype(np.float64)
        end = start + quat_rotate_vector(self._rotation, local)
        filtered = np.asarray(self._step_filter(start, end), dtype=np.float64)
        self._position = filtered.astype(np.float32)
        before = float(np.dot(end - start, end - start))
        after = float(np.dot(filtered - start, filtered - start))
        return after + _EPS < before
