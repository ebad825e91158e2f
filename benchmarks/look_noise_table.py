"""The look-noise table: each method at look noise 0 and 1 on the same episodes, with intervals.

    python benchmarks/look_noise_table.py --out DIR \\
        --row "VLV, shipped model" RUN_NOISE0[:METHOD] RUN_NOISE1[:METHOD] \\
        --row "Detection Seeker" ... \\
        [--compare "ROW_A" "ROW_B"]...

A run is an eval run folder (or shipped results holding only episodes.csv.gz); METHOD picks one
method of a run that holds several. Per row: SPL and success at each noise level (mean and
standard error over episodes) and the paired difference noise 1 minus noise 0 with a 95%
interval that resamples houses. Per --compare: ROW_B minus ROW_A at each noise level, paired the
same way. Writes table.md, table.json and look_noise.png (SPL per row at both levels) to DIR.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from sim_runner.metrics import MeanSE
from sim_runner.paired import METRICS, paired_comparison, pick_method
from sim_runner.report import read_records

LEVELS = ("0", "1")


def load(spec: str) -> tuple[list[Any], str]:
    """The records of RUN[:METHOD] and a label for them."""
    run, _, method = spec.partition(":")
    records = read_records(Path(run))
    chosen = pick_method(records, method or None, run)
    return [r for r in records if r.method == chosen], f"{Path(run).name}:{chosen}"


def diff(result: dict[str, Any], metric: str) -> dict[str, Any]:
    entry = result["groups"]["all"][metric]
    return {"b_minus_a": entry["b_minus_a"], "interval": entry["interval"]}


def build(
    rows: list[tuple[str, str, str]], compares: list[tuple[str, str]], resamples: int
) -> dict[str, Any]:
    """The table's numbers: per row, both levels and their paired difference; per compare, B - A
    at each level. All records must share their episodes (pairing checks it)."""
    data = {name: [load(s0), load(s1)] for name, s0, s1 in rows}
    table: dict[str, Any] = {"rows": {}, "compares": []}
    for name, levels in data.items():
        (r0, l0), (r1, l1) = levels
        paired = paired_comparison(r0, r1, resamples=resamples)
        table["rows"][name] = {
            "runs": [l0, l1],
            "episodes": paired["episodes"],
            "houses": paired["houses"],
            **{
                f"noise{lv}": {
                    m: MeanSE.of([float(getattr(r, m)) for r in rec]).to_dict() for m in METRICS
                }
                for lv, (rec, _) in zip(LEVELS, levels, strict=True)
            },
            "noise1_minus_noise0": {m: diff(paired, m) for m in METRICS},
        }
    for a, b in compares:
        if a not in data or b not in data:
            raise SystemExit(f"--compare names a row that is not given: {a!r} or {b!r}")
        entry: dict[str, Any] = {"a": a, "b": b}
        for k, lv in enumerate(LEVELS):
            paired = paired_comparison(data[a][k][0], data[b][k][0], resamples=resamples)
            entry[f"noise{lv}"] = {m: diff(paired, m) for m in METRICS}
        table["compares"].append(entry)
    return table


def _ms(x: dict[str, float]) -> str:
    return MeanSE.from_dict(x).format()


def _d(x: dict[str, Any]) -> str:
    lo, hi = x["interval"]
    return f"{x['b_minus_a']:+.3f} [{lo:+.3f}, {hi:+.3f}]"


def markdown(table: dict[str, Any]) -> str:
    lines = [
        "| method | SPL, noise 0 | SPL, noise 1 | noise 1 - noise 0, SPL (95%) | success, noise 0 "
        "| success, noise 1 | noise 1 - noise 0, success (95%) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, row in table["rows"].items():
        d = row["noise1_minus_noise0"]
        lines.append(
            f"| {name} | {_ms(row['noise0']['spl'])} | {_ms(row['noise1']['spl'])} "
            f"| {_d(d['spl'])} | {_ms(row['noise0']['success'])} "
            f"| {_ms(row['noise1']['success'])} | {_d(d['success'])} |"
        )
    if table["compares"]:
        lines += [
            "",
            "| B minus A | SPL, noise 0 (95%) | SPL, noise 1 (95%) | success, noise 0 | success, "
            "noise 1 |",
            "|---|---|---|---|---|",
        ]
        for c in table["compares"]:
            lines.append(
                f"| {c['b']} minus {c['a']} | {_d(c['noise0']['spl'])} | {_d(c['noise1']['spl'])} "
                f"| {_d(c['noise0']['success'])} | {_d(c['noise1']['success'])} |"
            )
    first = next(iter(table["rows"].values()))
    lines += [
        "",
        f"{first['episodes']} paired episodes in {first['houses']} houses per row. Cells: mean ± "
        "standard error; differences: mean paired difference and a 95% interval that resamples "
        "houses.",
    ]
    return "\n".join(lines) + "\n"


def plot(table: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(table["rows"])
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(1.8 + 1.9 * len(names), 3.8))
    for k, (lv, colour) in enumerate(zip(LEVELS, ("#4c72b0", "#dd8452"), strict=True)):
        means = [table["rows"][n][f"noise{lv}"]["spl"]["mean"] for n in names]
        ses = [table["rows"][n][f"noise{lv}"]["spl"]["se"] for n in names]
        ax.bar(
            x + (k - 0.5) * 0.38,
            means,
            0.38,
            yerr=ses,
            capsize=3,
            color=colour,
            label=f"look noise {lv}",
        )
    ax.set_xticks(x, [n.replace(", ", ",\n") for n in names], fontsize=8)
    ax.set_ylabel("SPL (mean ± s.e.)")
    ax.set_title("SPL with rooms that look like their type (0) or random (1)", fontsize=10)
    ax.legend(frameon=False, fontsize=8)
    save_figure(fig, ax, path)


def save_figure(fig: Any, ax: Any, path: Path) -> None:
    """The tables' plot style: no top and right spines, tight, 120 dpi; the figure closed."""
    import matplotlib.pyplot as plt

    ax.spines[["top", "right"]].set_visible(False)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_table(out: Path, table: dict[str, Any], text: str) -> None:
    """table.json and table.md into out (made if missing); the markdown printed."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.json").write_text(json.dumps(table, indent=2) + "\n")
    (out / "table.md").write_text(text)
    print(text)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument(
        "--row",
        nargs=3,
        action="append",
        required=True,
        metavar=("NAME", "RUN_NOISE0", "RUN_NOISE1"),
    )
    p.add_argument("--compare", nargs=2, action="append", default=[], metavar=("ROW_A", "ROW_B"))
    p.add_argument("--out", type=Path, required=True, help="folder for table.md/json/png")
    p.add_argument("--resamples", type=int, default=5000, help="bootstrap resamples")
    args = p.parse_args()
    table = build([tuple(r) for r in args.row], [tuple(c) for c in args.compare], args.resamples)
    write_table(args.out, table, markdown(table))
    plot(table, args.out / "look_noise.png")
    print(f"wrote table.md, table.json, look_noise.png to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
