"""The terms the robot, the server and the harness share (standard library only).

- ``CATEGORIES``: the object categories of ObjectGoal, in the Q-network's class order: the
  shipped model's five, the default of a model that names none. A model may have other classes
  (a checkpoint records its own; ``GET /v1/model`` lists the served one's); any class is a name
  ``is_category_name`` accepts.
- ``ACTIONS``: the agent's four discrete actions, as the planner's ``next_action`` names them and
  the simulators execute them; ``MOVE_ACTIONS``, the three that move the camera, is the
  Q-network's action axis (the value of an image is the max over those three).
- ``FORWARD_STEP_M`` and ``TURN_DEG``: what one ``move_forward`` and one turn do.
- ``DIRECTIONS``: a panorama's images, one every ``TURN_DEG`` degrees, which is also the number
  of directions each node of the topological graph scores.
- ``STOP_SCORE_THRESHOLD``: detections of the target count for Policy Stop above this score
  (the server's stop rule and the harness's calibration of stop distances both use it).
- ``METHOD_LAMBDAS``: the scoring presets a session is created with (``method``), as the
  weights (value, detection, spatial) of a direction's score; the two baselines weigh the
  value by zero, so a robot running one need not have its panoramas scored.

The robot, the server and the evaluation harness all import these from here (the client
package, which each of them has), so none of them reaches into another's code for them.
"""

from __future__ import annotations

import math
import re

CATEGORIES: tuple[str, ...] = ("bed", "chair", "couch", "dining_table", "toilet")
#: What a class may be called: a letter or digit, then up to 63 letters, digits, "_" or "-".
CATEGORY_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")

ACTIONS: tuple[str, ...] = ("move_forward", "turn_left", "turn_right", "stop")
MOVE_ACTIONS: tuple[str, ...] = ACTIONS[:3]

FORWARD_STEP_M = 0.25
TURN_DEG = 30.0
TURN_RAD = math.radians(TURN_DEG)

DIRECTIONS = round(360.0 / TURN_DEG)
DIRECTION_STEP_RAD = 2.0 * math.pi / DIRECTIONS

#: Detections count for Policy Stop above this score.
STOP_SCORE_THRESHOLD = 0.75

#: The methods of the paper as presets: (value, detection, spatial) weights of f_comb.
METHOD_LAMBDAS: dict[str, tuple[float, float, float]] = {
    "vlv": (1.0, 1.0, 1.0),
    "detection_seeker": (0.0, 1.0, 1.0),
    "topological_exploration": (0.0, 0.0, 1.0),
}


def is_category_name(name: object) -> bool:
    """Whether name can name a class ("tv_monitor" can; "", "a b" and 65 letters cannot)."""
    return isinstance(name, str) and CATEGORY_NAME.fullmatch(name) is not None
