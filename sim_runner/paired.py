"""Paired comparisons of two evaluations on the same episodes, with house-clustered intervals.

Two methods (or two models) run on the same episodes differ per episode; the mean of those
differences is the comparison. Its uncertainty comes mostly from the houses: the episodes of one
house share its layout, so 150 episodes from 20 houses are closer to 20 draws than 150. The
interval is therefore a cluster bootstrap: resample houses with replacement, keep all of each
picked house's episodes, and take the mean difference of each resample (percentile interval).

``python -m sim_runner report --paired RUN_A RUN_B`` prints it; ``paired_comparison`` is the
function behind it. A side may be several runs of one recipe (``RUN_A1,RUN_A2``: seeds), averaged
per episode (``paired_comparison_of_means``).
"""

from __future__ import annotations

import csv
import json
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sim_runner.metrics import EpisodeRecord, run_categories

#: What is compared, per episode: the field of the record.
METRICS = ("spl", "success")
#: Below this many houses a percentile interval says little; the result carries a warning.
FEW_HOUSES = 8


def pick_method(records: Sequence[EpisodeRecord], method: str | None, run: str) -> str:
    """The method whose records to compare: the given one (ValueError if the run lacks it),
    else the run's only method (ValueError if it holds several)."""
    methods = list(dict.fromkeys(r.method for r in records))
    if method is not None:
        if method not in methods:
            raise ValueError(f"{run} has no records of method {method!r} (it has {methods})")
        return method
    if len(methods) != 1:
        raise ValueError(f"{run} holds several methods {methods}: say which with --methods A B")
    return methods[0]


def pair_records(
    a: Sequence[EpisodeRecord], b: Sequence[EpisodeRecord]
) -> list[tuple[EpisodeRecord, EpisodeRecord]]:
    """The (a, b) records of each episode both hold, in a's order; ValueError when an episode
    id names different episodes (scene, category or start) in the two, or none is shared."""
    by_id = {r.episode_id: r for r in b}
    pairs = []
    for ra in a:
        rb = by_id.get(ra.episode_id)
        if rb is None:
            continue
        same = (
            ra.scene_id == rb.scene_id
            and ra.category == rb.category
            and np.allclose(ra.start, rb.start, atol=1e-6)
        )
        if not same:
            raise ValueError(
                f"episode {ra.episode_id} is not the same episode in the two runs "
                f"({ra.scene_id} {ra.category} vs {rb.scene_id} {rb.category}): were they made "
                "with the same --split, --seed and --episodes?"
            )
        if ra.legacy_l != rb.legacy_l:
            old = "A" if ra.legacy_l else "B"
            raise ValueError(
                f"episode {ra.episode_id}: run {old} measured SPL's l to the goal, the other to "
                "the success region, so their SPL cannot be paired; run both with this version"
            )
        pairs.append((ra, rb))
    if not pairs:
        raise ValueError("the two runs share no episode id: nothing to pair")
    return pairs


def cluster_interval(
    diff: np.ndarray,
    clusters: np.ndarray,
    resamples: int = 5000,
    level: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile interval of the mean of diff when whole clusters (houses) are resampled
    with replacement, all of each picked cluster's values kept."""
    _, index = np.unique(clusters, return_inverse=True)
    n = np.bincount(index).astype(np.float64)
    sums = np.bincount(index, weights=diff)
    rng = np.random.default_rng(seed)
    picks = rng.integers(len(n), size=(resamples, len(n)))
    counts = np.zeros((resamples, len(n)))
    np.add.at(counts, (np.arange(resamples)[:, None], picks), 1.0)
    means = (counts @ sums) / (counts @ n)
    tail = 100.0 * (1.0 - level) / 2.0
    lo, hi = np.percentile(means, [tail, 100.0 - tail])
    return float(lo), float(hi)


def mean_over_runs(
    runs: Sequence[Sequence[EpisodeRecord]],
) -> tuple[list[EpisodeRecord], dict[str, np.ndarray]]:
    """The episodes every run holds (the first run's records, in its order) and, per metric,
    each episode's mean over the runs: several trainings of one recipe (seeds) become one side
    of a comparison. ValueError as pair_records where the runs name different episodes."""
    if not runs:
        raise ValueError("no run to average")
    kept = list(runs[0])
    for other in runs[1:]:
        kept = [ra for ra, _ in pair_records(kept, other)]
    by_id = [{r.episode_id: r for r in run} for run in runs]
    aligned = [[records[k.episode_id] for k in kept] for records in by_id]
    values = {
        m: np.array([[float(getattr(r, m)) for r in run] for run in aligned]).mean(axis=0)
        for m in METRICS
    }
    return kept, values


def paired_comparison(
    a: Sequence[EpisodeRecord],
    b: Sequence[EpisodeRecord],
    resamples: int = 5000,
    level: float = 0.95,
    seed: int = 0,
) -> dict[str, Any]:
    """B minus A on the episodes both ran: per metric, overall and per category, the two
    means, their mean difference and its house-clustered interval; and the per-episode rows."""
    return paired_comparison_of_means([a], [b], resamples, level, seed)


def paired_comparison_of_means(
    a_runs: Sequence[Sequence[EpisodeRecord]],
    b_runs: Sequence[Sequence[EpisodeRecord]],
    resamples: int = 5000,
    level: float = 0.95,
    seed: int = 0,
) -> dict[str, Any]:
    """paired_comparison where each side is several runs (one recipe trained with several
    seeds, say): each episode's value on a side is its mean over that side's runs, so seed
    noise is averaged per episode before the houses are resampled."""
    kept_a, values_a = mean_over_runs(a_runs)
    kept_b, values_b = mean_over_runs(b_runs)
    pairs = pair_records(kept_a, kept_b)
    index_a = {r.episode_id: k for k, r in enumerate(kept_a)}
    index_b = {r.episode_id: k for k, r in enumerate(kept_b)}
    take_a = np.array([index_a[ra.episode_id] for ra, _ in pairs])
    take_b = np.array([index_b[ra.episode_id] for ra, _ in pairs])
    va_all = {m: values_a[m][take_a] for m in METRICS}
    vb_all = {m: values_b[m][take_b] for m in METRICS}
    houses = np.array([ra.scene_id for ra, _ in pairs])
    category = np.array([ra.category for ra, _ in pairs])
    groups: dict[str, np.ndarray] = {"all": np.ones(len(pairs), bool)}
    present = [c for c in run_categories(ra for ra, _ in pairs) if (category == c).any()]
    groups.update({c: category == c for c in present})
    result: dict[str, Any] = {
        "episodes": len(pairs),
        "houses": len(set(houses.tolist())),
        "level": level,
        "resamples": resamples,
        "seed": seed,
        "methods": [pairs[0][0].method, pairs[0][1].method],
        "runs": [len(a_runs), len(b_runs)],
        "groups": {},
    }
    if result["houses"] < FEW_HOUSES:
        result["warning"] = (
            f"only {result['houses']} houses: the interval resamples too few clusters to be trusted"
        )
    for name, mask in groups.items():
        entry: dict[str, Any] = {"episodes": int(mask.sum()), "houses": len(set(houses[mask]))}
        for metric in METRICS:
            va, vb = va_all[metric][mask], vb_all[metric][mask]
            lo, hi = cluster_interval(vb - va, houses[mask], resamples, level, seed)
            entry[metric] = {
                "a": float(va.mean()),
                "b": float(vb.mean()),
                "b_minus_a": float((vb - va).mean()),
                "interval": [lo, hi],
            }
        result["groups"][name] = entry
    result["rows"] = [
        {
            "episode_id": ra.episode_id,
            "scene_id": ra.scene_id,
            "category": ra.category,
            "difficulty": ra.difficulty,
            **{f"{m}_a": float(va_all[m][k]) for m in METRICS},
            **{f"{m}_b": float(vb_all[m][k]) for m in METRICS},
        }
        for k, (ra, _) in enumerate(pairs)
    ]
    return result


def format_paired(result: dict[str, Any], label_a: str, label_b: str) -> str:
    """The comparison as a Markdown table: one row per group and metric."""
    pct = round(100 * result["level"])
    lines = [
        f"B = {label_b} minus A = {label_a}: {result['episodes']} paired episodes in "
        f"{result['houses']} houses; {pct}% intervals resample houses "
        f"({result['resamples']} resamples)",
    ]
    runs = result.get("runs", [1, 1])
    if runs != [1, 1]:
        lines.append(
            f"each episode's value on a side is its mean over that side's runs "
            f"(A: {runs[0]}, B: {runs[1]})"
        )
    lines += [
        "",
        f"| group | episodes | metric | A | B | B - A | {pct}% interval |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, entry in result["groups"].items():
        for metric in METRICS:
            m = entry[metric]
            lo, hi = m["interval"]
            lines.append(
                f"| {name} | {entry['episodes']} | {metric} | {m['a']:.3f} | {m['b']:.3f} "
                f"| {m['b_minus_a']:+.3f} | [{lo:+.3f}, {hi:+.3f}] |"
            )
    if "warning" in result:
        lines += ["", f"warning: {result['warning']}"]
    return "\n".join(lines)


def write_paired(out: Path, result: dict[str, Any], label_a: str, label_b: str) -> list[Path]:
    """paired.json (the result without rows), paired.csv (one row per episode), paired.md and
    paired.png (each group's difference and interval; with matplotlib) into out; the paths
    written."""
    out.mkdir(parents=True, exist_ok=True)
    summary = {k: v for k, v in result.items() if k != "rows"}
    summary["a"], summary["b"] = label_a, label_b
    paths = [out / "paired.json", out / "paired.csv", out / "paired.md", out / "paired.png"]
    paths[0].write_text(json.dumps(summary, indent=2) + "\n")
    with paths[1].open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(result["rows"][0]))
        writer.writeheader()
        writer.writerows(result["rows"])
    paths[2].write_text(format_paired(result, label_a, label_b) + "\n")
    if not _plot(paths[3], result, label_a, label_b):
        paths.pop()
    return paths


def _plot(path: Path, result: dict[str, Any], label_a: str, label_b: str) -> bool:
    """paired.png; False (nothing drawn) where matplotlib is not installed (the harness)."""
    try:
        import matplotlib
    except ImportError:
        return False

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result["groups"])
    width = 4.5 * len(METRICS)
    fig, axes = plt.subplots(
        1, len(METRICS), figsize=(width, 0.5 * len(names) + 1.8), layout="constrained"
    )
    for k, metric in enumerate(METRICS):
        ax = np.atleast_1d(axes)[k]
        y = np.arange(len(names))[::-1]
        mid = [result["groups"][n][metric]["b_minus_a"] for n in names]
        lo = [result["groups"][n][metric]["interval"][0] for n in names]
        hi = [result["groups"][n][metric]["interval"][1] for n in names]
        ax.errorbar(mid, y, xerr=[np.subtract(mid, lo), np.subtract(hi, mid)], fmt="o", capsize=3)
        ax.axvline(0.0, color="grey", lw=0.8)
        ax.set_yticks(y, [f"{n} ({result['groups'][n]['episodes']})" for n in names])
        ax.set_xlabel(f"{metric}: B - A")
    title = (
        f"B = {label_b} minus A = {label_a}, {round(100 * result['level'])}% intervals "
        f"resampling {result['houses']} houses"
    )  # wrapped to the figure's width (about 14 characters an inch at this size)
    fig.suptitle(textwrap.fill(title, int(14 * width)), fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True
