"""An ablation table (the paper's Table S6): models trained with one setting changed, evaluated
on the same episodes, each against the base setting.

    python benchmarks/ablation_table.py --out DIR \\
        --row "Base setting" RUN[:METHOD] \\
        --row "True actions" RUN[:METHOD] ...

The first --row is the base. A run is an eval run folder (or shipped results holding only
episodes.csv.gz); METHOD picks one method of a run that holds several. Per row: SPL by
difficulty and overall, success overall (mean and standard error over episodes), and the row
minus the base, paired per episode, with a 95% interval that resamples houses. Writes
table.md, table.json and ablations.png (the paired SPL differences with their intervals) to DIR.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
from look_noise_table import _d, _ms, diff, load, save_figure, write_table

from sim_runner.metrics import DIFFICULTIES, MeanSE
from sim_runner.paired import METRICS, paired_comparison


def build(rows: list[tuple[str, str]], resamples: int) -> dict[str, Any]:
    """Per row: SPL by difficulty and overall, success, and the row minus the base (paired;
    all rows must share their episodes, which the pairing checks)."""
    data = {name: load(spec) for name, spec in rows}
    if len(data) != len(rows):
        raise SystemExit("each --row needs its own name")
    base_name = rows[0][0]
    base = data[base_name][0]
    table: dict[str, Any] = {"base": base_name, "rows": {}}
    for name, (records, label) in data.items():
        entry: dict[str, Any] = {
            "run": label,
            "episodes": len(records),
            "spl_by_difficulty": {
                d: MeanSE.of([r.spl for r in records if r.difficulty == d]).to_dict()
                for d in DIFFICULTIES
            },
            **{m: MeanSE.of([float(getattr(r, m)) for r in records]).to_dict() for m in METRICS},
        }
        if name != base_name:
            paired = paired_comparison(base, records, resamples=resamples)
            entry["minus_base"] = {m: diff(paired, m) for m in METRICS}
            entry["houses"] = paired["houses"]
            entry["paired_episodes"] = paired["episodes"]
        table["rows"][name] = entry
    return table


def markdown(table: dict[str, Any]) -> str:
    head = " | ".join(f"SPL, {d}" for d in DIFFICULTIES)
    lines = [
        f"| setting | {head} | **SPL** | success | SPL minus base (95%) | success minus base "
        "(95%) |",
        "|---|" + "---|" * (len(DIFFICULTIES) + 4),
    ]
    for name, row in table["rows"].items():
        cells = " | ".join(_ms(row["spl_by_difficulty"][d]) for d in DIFFICULTIES)
        d = row.get("minus_base")
        versus = f"{_d(d['spl'])} | {_d(d['success'])}" if d else " | "
        lines.append(
            f"| {name} | {cells} | **{_ms(row['spl'])}** | {_ms(row['success'])} | {versus} |"
        )
    paired = [r for r in table["rows"].values() if "houses" in r]
    where = (
        f"{paired[0]['paired_episodes']} paired episodes in {paired[0]['houses']} houses"
        if paired
        else "one row only"
    )
    lines += [
        "",
        f"{where}. Cells: mean ± standard error over episodes; differences: the row minus "
        f"{table['base']}, the mean paired difference and a 95% interval that resamples houses.",
    ]
    return "\n".join(lines) + "\n"


def plot(table: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n for n, r in table["rows"].items() if "minus_base" in r]
    y = np.arange(len(names))[::-1]
    means = [table["rows"][n]["minus_base"]["spl"]["b_minus_a"] for n in names]
    lows = [table["rows"][n]["minus_base"]["spl"]["interval"][0] for n in names]
    highs = [table["rows"][n]["minus_base"]["spl"]["interval"][1] for n in names]
    err = np.array([np.subtract(means, lows), np.subtract(highs, means)])
    fig, ax = plt.subplots(figsize=(6.4, 1.2 + 0.55 * len(names)))
    ax.errorbar(means, y, xerr=err, fmt="o", color="#4c72b0", capsize=4)
    ax.axvline(0.0, color="0.5", lw=0.8)
    ax.set_yticks(y, names, fontsize=9)
    ax.set_xlabel(f"SPL minus {table['base']} (paired, 95% interval over houses)")
    save_figure(fig, ax, path)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--row", nargs=2, action="append", required=True, metavar=("NAME", "RUN"))
    p.add_argument("--out", type=Path, required=True, help="folder for table.md/json/png")
    p.add_argument("--resamples", type=int, default=5000, help="bootstrap resamples")
    args = p.parse_args()
    table = build([tuple(r) for r in args.row], args.resamples)
    write_table(args.out, table, markdown(table))
    if len(table["rows"]) > 1:
        plot(table, args.out / "ablations.png")
    print(f"wrote table.md, table.json and the plot to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
