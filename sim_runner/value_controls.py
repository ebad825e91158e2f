"""Value controls: does the value help because it knows its category, or for any reason?

A control replaces the 12 values the server would compute from a panorama with values the
agent computes from ``/v1/value`` itself, and sends them to ``next_goal`` as
``panorama.values``. The server stays the product; the control lives in the agent and shows in
the run's configuration and in the records' method label (``vlv+wrong-category``).

- ``right-head``: the target's own head. The same decisions as sending the images (a test
  holds the two paths equal); the reference the others are compared with.
- ``wrong-category``: another class's head, a fixed derangement (bed scored with chair's,
  chair with couch's, couch with dining table's, dining table with toilet's, toilet with bed's).
- ``mean-head``: the mean of the five heads: "looks promising for something".
- ``shuffled``: the target's values, permuted among the 12 directions of each panorama.
- ``untrained``: the target's head of the untrained network at the model's input size, from a
  second server that serves it (``VLV_UNTRAINED``).

If the value is semantic, each control loses SPL against ``right-head`` on the same episodes
(``report --paired``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from client import ValueResult
from client.vocabulary import CATEGORIES

VALUE_CONTROLS: tuple[str, ...] = (
    "right-head",
    "wrong-category",
    "mean-head",
    "shuffled",
    "untrained",
)


def wrong_category(category: str, classes: Sequence[str] = CATEGORIES) -> str:
    """The class whose head scores category under ``wrong-category``: the next in the model's
    class order (classes, as /v1/value gives them)."""
    at = list(classes).index(category)
    return classes[(at + 1) % len(classes)]


#: wrong_category of each of the five, for the shipped model.
WRONG_CATEGORY: dict[str, str] = {c: wrong_category(c) for c in CATEGORIES}


def control_label(control: str) -> str:
    """The records' method label of vlv under a control."""
    return f"vlv+{control}"


def parse_label(method: str) -> str | None:
    """The control of a method label (``vlv+shuffled`` -> ``shuffled``), None for a method."""
    if not method.startswith("vlv+"):
        return None
    control = method[len("vlv+") :]
    if control not in VALUE_CONTROLS:
        raise ValueError(f"unknown value control {control!r}; expected one of {VALUE_CONTROLS}")
    return control


def control_values(
    control: str, result: ValueResult, category: str, rng: np.random.Generator
) -> np.ndarray:
    """The (12,) values a control sends for one panorama, from /v1/value's result on its
    images (for ``untrained``: the untrained server's result)."""
    if control in ("right-head", "untrained"):
        values = result.for_class(category)
    elif control == "wrong-category":
        values = result.for_class(wrong_category(category, result.classes))
    elif control == "mean-head":
        values = result.values.mean(axis=1)
    elif control == "shuffled":
        values = rng.permutation(result.for_class(category))
    else:
        raise ValueError(f"unknown value control {control!r}; expected one of {VALUE_CONTROLS}")
    return np.asarray(values, np.float64)
