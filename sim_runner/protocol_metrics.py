"""habitat-lab's ObjectNav metrics of a Habitat run, beside the project's tables.

habitat-lab (habitat-lab/habitat/tasks/nav/nav.py) measures, at an episode's end:

- ``success``: 1 when the agent called stop within success_distance (0.1 m) of a goal's view
  point (Success), else 0;
- ``spl``: success * l / max(l, p) (SPL), l the geodesic distance from the start to the
  nearest view point at reset (DistanceToGoal), p the sum of the agent's 3-D step lengths;
- ``soft_spl``: max(0, 1 - d / l) * l / max(l, p) (SoftSPL), d the final distance_to_goal;
- ``distance_to_goal``: d, the geodesic distance from the agent's last point to the nearest
  view point (DistanceToGoal).

A Habitat run's records hold them: success, spl (from l = shortest_m and p = travelled_m, as the
Habitat backend measures them), final_distance_m = d. Where l is 0 (the agent starts on a view
point) habitat-lab divides by zero; here the ratio l / max(l, p) is 1 and soft success is 1 at
d = 0, else 0.

Episodes of categories the model does not know are not run: unless the run skips them, each
counts as an agent that stopped where it started (success 0, spl 0, soft_spl 0,
distance_to_goal its start's distance), and a coverage line says how many and of which
categories. It also counts the run episodes whose goals all lie on another floor than their
start (sim_runner.habitat_floors): the agent maps and plans one floor, so they are unreachable
by design (they are run and scored as any other).
"""

from __future__ import annotations

import math
import textwrap
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from sim_runner.metrics import EpisodeRecord, MeanSE
from sim_runner.report_terminal import WIDTH

#: habitat-lab's measure names, in the order its ObjectNav reports them.
HABITAT_METRICS: tuple[str, ...] = ("success", "spl", "soft_spl", "distance_to_goal")


def soft_spl(shortest_m: float, travelled_m: float, final_distance_m: float) -> float:
    """habitat-lab's SoftSPL of one episode: max(0, 1 - d / l) * l / max(l, p)."""
    l_m, p_m, d_m = float(shortest_m), float(travelled_m), float(final_distance_m)
    if l_m == 0.0:
        return 1.0 if d_m == 0.0 else 0.0
    soft = max(0.0, 1.0 - d_m / l_m)
    return soft * l_m / max(l_m, p_m)


def episode_metrics(record: EpisodeRecord) -> dict[str, float]:
    """The four measures of one run episode."""
    return {
        "success": float(record.success),
        "spl": float(record.spl),
        "soft_spl": soft_spl(record.shortest_m, record.travelled_m, record.final_distance_m),
        "distance_to_goal": float(record.final_distance_m),
    }


def unknown_metrics(distance_m: float) -> dict[str, float]:
    """The four measures of an episode that was not run: the agent stopped at its start."""
    return {"success": 0.0, "spl": 0.0, "soft_spl": 0.0, "distance_to_goal": float(distance_m)}


def protocol_summary(
    records: Sequence[EpisodeRecord],
    unknown: Iterable[Mapping[str, Any]],
    *,
    skip_unknown: bool = False,
    other_floor: Iterable[Mapping[str, Any]] = (),
) -> dict[str, Any]:
    """habitat-lab's metrics (mean ± se) per stop mode and method, and the coverage.

    unknown: the episodes not run, each {"episode_id", "category", "distance_m"}; they count
    in every method's means unless skip_unknown. distance_to_goal's mean is over the episodes
    whose distance is finite (an agent can end where no goal is reachable): ``unreachable``
    counts the others. other_floor: the run episodes whose goals lie on another floor only
    ({"episode_id", "category", ...}). JSON-able.
    """
    unknown, other_floor = list(unknown), list(other_floor)
    scored_unknown = [] if skip_unknown else [unknown_metrics(u["distance_m"]) for u in unknown]
    stops: dict[str, dict[str, Any]] = {}
    groups: dict[tuple[str, str], list[dict[str, float]]] = {}
    for r in records:
        groups.setdefault((r.stop, r.method), []).append(episode_metrics(r))
    for (stop, method), rows in groups.items():
        rows = rows + scored_unknown
        block: dict[str, Any] = {"n": len(rows), "run": len(rows) - len(scored_unknown)}
        for metric in HABITAT_METRICS:
            values = [row[metric] for row in rows]
            finite = [v for v in values if math.isfinite(v)]
            block[metric] = MeanSE.of(finite).to_dict()
            if metric == "distance_to_goal":
                block["unreachable"] = len(values) - len(finite)
        stops.setdefault(stop, {})[method] = block
    return {
        "metrics": list(HABITAT_METRICS),
        "episodes_run": len({(r.scene_id, r.episode_id) for r in records}),
        "unknown_episodes": len(unknown),
        "unknown_by_category": dict(sorted(Counter(u["category"] for u in unknown).items())),
        "skip_unknown": bool(skip_unknown),
        "other_floor_episodes": len(other_floor),
        "other_floor_by_category": dict(
            sorted(Counter(o["category"] for o in other_floor).items())
        ),
        "stops": stops,
    }


def merged_protocol(
    records: Sequence[EpisodeRecord], configs: Sequence[Mapping[str, Any]]
) -> dict[str, Any]:
    """What a report over several runs' folders records of habitat-lab's metrics: where every
    run is a Habitat one, the metrics of the merged records, the runs' episodes not run and
    those with goals on another floor only (each once), and the detector and the benchmark
    where the runs agree on them; else nothing."""
    if not configs or any(c.get("habitat_metrics") is None for c in configs):
        return {}
    listed = {u["episode_id"]: u for c in configs for u in c.get("unknown_episodes") or []}
    unknown = list(listed.values())
    skip = any(c["habitat_metrics"].get("skip_unknown") for c in configs)
    floors = {o["episode_id"]: o for c in configs for o in c.get("other_floor_episodes") or []}
    summary = protocol_summary(records, unknown, skip_unknown=skip, other_floor=floors.values())
    out: dict[str, Any] = {
        "unknown_episodes": unknown,
        "other_floor_episodes": list(floors.values()),
        "habitat_metrics": summary,
    }
    for key in ("detector", "benchmark"):
        values = [c.get(key) for c in configs]
        if all(v == values[0] for v in values):
            out[key] = values[0]
    return out


def coverage_line(summary: Mapping[str, Any]) -> str:
    """How many episodes of the split were run, and what became of the others."""
    episodes_run = int(summary["episodes_run"])
    n_unknown = int(summary["unknown_episodes"])
    total = episodes_run + n_unknown
    if not n_unknown:
        line = f"coverage: {episodes_run} of {total} episodes run (every category is known)"
    else:
        which = ", ".join(f"{c} {n}" for c, n in summary["unknown_by_category"].items())
        fate = "left out" if summary["skip_unknown"] else "scored as failures"
        line = (
            f"coverage: {episodes_run} of {total} episodes run; {n_unknown} of categories the "
            f"model does not know ({which}) {fate}"
        )
    n_other = int(summary.get("other_floor_episodes", 0))  # absent in older summaries
    if not n_other:
        return line
    which = ", ".join(f"{c} {n}" for c, n in summary["other_floor_by_category"].items())
    return (
        f"{line}; {n_other} run with goals only on another floor than the start ({which}), "
        "unreachable by design (one floor is mapped at a time)"
    )


def detector_line(detector: Mapping[str, Any]) -> str:
    """The run's detector, and whether it is privileged."""
    if detector.get("privileged"):
        return "detector: ground truth from the simulator's semantic image (privileged)"
    if detector.get("kind") == "module":
        return f"detector: {detector['name']} (not privileged)"
    return "detector: none"


def format_protocol(summary: Mapping[str, Any], config: Mapping[str, Any]) -> str:
    """The section tables.md and the terminal give habitat-lab's metrics: a title, the
    benchmark, detector and coverage lines, and one row per method (mean ± se)."""
    benchmark = (config.get("benchmark") or {}).get("name")
    title = "habitat-lab's ObjectNav metrics" + (f" ({benchmark})" if benchmark else "")
    notes = [detector_line(config.get("detector") or {}), coverage_line(summary)]
    lines = [f"== {title} ==", "", *(textwrap.fill(n, WIDTH) for n in notes), ""]
    header = ["method", *HABITAT_METRICS, "n"]
    rows = []
    for stop, methods in summary["stops"].items():
        for method, block in methods.items():
            label = f"{method} ({stop} stop)" if len(summary["stops"]) > 1 else method
            cells = [MeanSE.from_dict(block[m]).format() for m in HABITAT_METRICS]
            rows.append([label, *cells, str(block["n"])])
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    for row in [header, ["-" * w for w in widths], *rows]:
        cells = [row[0].ljust(widths[0]), *(c.rjust(w) for c, w in zip(row[1:], widths[1:]))]
        lines.append("  ".join(cells).rstrip())
    return "\n".join([*lines, ""])


def protocol_section(config: Mapping[str, Any] | None, *, markdown: bool = False) -> list[str]:
    """The lines of habitat-lab's section after a run's tables where its config holds
    habitat_metrics (a Habitat run), else none; markdown: tables.md's, a heading and the rest
    as a fixed-width block."""
    if not config or not config.get("habitat_metrics"):
        return []
    title, *rest = format_protocol(config["habitat_metrics"], config).splitlines()
    if not markdown:
        return [title, *rest]
    return [f"## {title.strip('= ')}", "", "```", *rest[1:], "```", ""]
