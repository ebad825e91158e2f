"""What a run's reports call things: the titles of stop modes, metrics, difficulties and classes.

The tables (sim_runner.report) and the plots (sim_runner.report_plots) both print them.
"""

from __future__ import annotations

from client.vocabulary import CATEGORIES

STOP_TITLES = {
    "oracle": "Oracle Stop",
    "policy": "Policy Stop",
    "none": "No stop (calibration runs)",
}
METRIC_TITLES = {"spl": "SPL", "success": "Success rate"}
DIFFICULTY_TITLES = {"easy": "Easy", "medium": "Medium", "hard": "Hard", "overall": "Overall"}
DIFFICULTY_RANGES = {"easy": "≤ 3 m", "medium": "3–5 m", "hard": "5–15 m"}
CLASS_TITLES = {c: c.replace("_", " ").title() for c in CATEGORIES}


def class_title(name: str) -> str:
    """A class's title ("tv_monitor" -> "Tv Monitor"; the five's as CLASS_TITLES)."""
    return CLASS_TITLES.get(name) or name.replace("_", " ").title()
