"""Repainted twins of the tours: the same steps drawn in other walls and floors, so a value
cannot tell a house, or where in it a target lies, by its paint.

``tours --world-control paint-swap`` walks the same tours step for step (the walker's draws do
not depend on the pixels) in the houses repainted; ``train --twins DIR [DIR ...]`` takes such
datasets beside ``--tours``, each a repaint of its own (``tours --paint-draw K``). Every
transition of the tours then has a twin in each set: the same labels (pseudo-actions, rewards,
returns: they come from the tours, the twins only change what the network sees), its frames
looked up in that set's features. Minibatches are drawn uniformly over all of them, so with K
sets K of every K + 1 transitions the head learns from show a house in another paint.

The twins' features hold only the views the run learns from (``--views``), so their table
rows are laid out (step, chosen view) where the tours' are (step, every view): twin_rows maps
one onto the other.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

#: The arrays a twin must share with its tours, step for step: where it stood and what it did,
#: saw and was rewarded for. The frames (and nothing else) differ.
SAME_STEPS = ("tour", "t", "xy", "heading", "action", "det_score", "visible")


def check_twins(tours: Any, twins: Any) -> dict[str, Any]:
    """ValueError unless twins are the tours' steps drawn again (the same scenes, steps and
    SAME_STEPS arrays, another dataset under a world control); what a report records."""
    mt, mw = tours.manifest, twins.manifest
    control = (mw.get("config") or {}).get("world_control")
    if control is None:
        raise ValueError(
            f"{twins.root} is not drawn under a world control: make twins with "
            "tours --world-control paint-swap and the tours' own options"
        )
    for key in ("split", "scenes", "steps", "views"):
        if mt.get(key) != mw.get(key):
            raise ValueError(f"{twins.root} has other {key} than the tours {tours.root}")
    for key in SAME_STEPS:
        a, b = np.asarray(getattr(tours, key)), np.asarray(getattr(twins, key))
        if a.shape != b.shape or not np.array_equal(a, b, equal_nan=True):
            raise ValueError(
                f"{twins.root} is not the tours {tours.root} step for step ({key} differs): "
                "make it with the tours' seed, houses and options"
            )
    draw = int((mw.get("config") or {}).get("paint_draw", 0))
    return {
        "dataset": str(twins.root),
        "world_control": control,
        "paint_draw": draw,
        "steps": int(mw["steps"]),
    }


def check_twin_sets(tours: Any, sets: list[Any]) -> list[dict[str, Any]]:
    """check_twins for each set, and ValueError when two sets are one repaint (the same paint
    draw): a second copy of a paint teaches nothing a first did not. Their records, in order."""
    infos = [check_twins(tours, twins) for twins in sets]
    draws = [info["paint_draw"] for info in infos]
    for k, draw in enumerate(draws):
        if draw in draws[:k]:
            raise ValueError(
                f"{sets[k].root} is the same repaint as {sets[draws.index(draw)].root} "
                f"(paint draw {draw}): draw further twins with tours --paint-draw and another K"
            )
    return infos


def twin_cache(fingerprint: str, draw: int) -> str:
    """The features cache file of a twin set (trunk fingerprint, paint draw): draw 0's name
    is the one a single set always had."""
    return (
        f"features-twins-{fingerprint}.npy"
        if draw == 0
        else f"features-twins{draw}-{fingerprint}.npy"
    )


def twin_rows(rows: np.ndarray, all_views: int, views: tuple[int, ...], offset: int) -> np.ndarray:
    """Table rows of the twins' frames: rows n * all_views + v of the tours' features ->
    offset + n * len(views) + views.index(v). ValueError for a view not among views."""
    rows = np.asarray(rows, np.int64)
    position = np.full(all_views, -1, np.int64)
    position[list(views)] = np.arange(len(views))
    step, view = np.divmod(rows, all_views)
    where = position[view]
    if (where < 0).any():
        missing = sorted(set(view[where < 0].tolist()))
        raise ValueError(f"views {missing} have no twin features (the twins hold {views})")
    return offset + step * len(views) + where


def twin_transitions(transitions: Any, all_views: int, views: tuple[int, ...], offset: int) -> Any:
    """The transitions with their frames in the twins: the same labels, before and after
    mapped by twin_rows (concatenate with concat_transitions at offset 0)."""
    return dataclasses.replace(
        transitions,
        before=twin_rows(transitions.before, all_views, views, offset),
        after=twin_rows(transitions.after, all_views, views, offset),
    )
