"""What each model runtime costs navigation on this CPU: eval paired against fp32 torch.

    python benchmarks/bench_runtime_navigation.py --runtimes bf16 int8 --episodes 200 \\
        --workers 2 --out runs/runtime-navigation \\
        --records service/model/default/runtime-navigation.json

Runs ``python -m sim_runner eval --method vlv`` on the same val episodes once with fp32 torch
and once with each runtime named (a spawned server each, ``--runtime`` fixed), then compares
each runtime with torch, paired by episode, the interval resampling houses
(``sim_runner.paired``). Writes OUT/navigation.json (the comparisons, the CPU and the
commands) and each comparison's table and plot under OUT/paired-RUNTIME/; with --records, it
also puts one record per runtime for this CPU kind into that file (replacing this kind's
older record of the runtime), the file a server choosing its runtime reads
(service.inference.runtimes.navigation): a runtime whose record here failed (SPL below -0.01
on average, or its whole interval below zero) is never served by ``VLV_RUNTIME=auto`` on a CPU
of this kind.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runtimes", nargs="+", default=["bf16", "int8"])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--split", default="val", help="which houses (val: never the test set)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--checkpoint", type=Path, help="the model (default: the shipped)")
    parser.add_argument("--out", type=Path, default=Path("runs/runtime-navigation"))
    parser.add_argument("--records", type=Path, help="the navigation records file to update")
    parser.add_argument("--eval-args", nargs=argparse.REMAINDER, default=[])
    args = parser.parse_args()

    from service.inference.runtimes.cpu import cpu_info
    from service.inference.runtimes.navigation import NavigationRecord, load_records, save_records
    from sim_runner.paired import paired_comparison, write_paired
    from sim_runner.report import read_jsonl

    cpu = cpu_info()
    commands, seconds = {}, {}
    for runtime in ["torch", *args.runtimes]:
        cmd = [
            sys.executable,
            "-m",
            "sim_runner",
            "eval",
            "--method",
            "vlv",
            "--split",
            args.split,
            "--episodes",
            str(args.episodes),
            "--seed",
            str(args.seed),
            "--workers",
            str(args.workers),
            "--runtime",
            runtime,
            "--out",
            str(args.out / runtime),
            *(["--checkpoint", str(args.checkpoint)] if args.checkpoint else []),
            *args.eval_args,
        ]
        commands[runtime] = " ".join(cmd[1:])
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True)
        seconds[runtime] = round(time.perf_counter() - t0, 1)

    reference = read_jsonl(args.out / "torch" / "episodes.jsonl")
    comparisons, records = {}, []
    for runtime in args.runtimes:
        result = paired_comparison(reference, read_jsonl(args.out / runtime / "episodes.jsonl"))
        write_paired(args.out / f"paired-{runtime}", result, "torch", runtime)
        spl = result["groups"]["all"]["spl"]
        record = NavigationRecord(
            runtime=runtime,
            cpu_kind=cpu.kind,
            cpu_name=cpu.name,
            episodes=result["episodes"],
            spl_difference=spl["b_minus_a"],
            interval=(spl["interval"][0], spl["interval"][1]),
            command=f"python benchmarks/bench_runtime_navigation.py --runtimes {runtime} "
            f"--episodes {args.episodes} --workers {args.workers} --split {args.split}",
        )
        records.append(record)
        comparisons[runtime] = {
            "record": record.to_dict(),
            "failed": record.failed,
            "houses": result["houses"],
            "success": result["groups"]["all"]["success"],
            "by_category": {k: v["spl"] for k, v in result["groups"].items() if k != "all"},
        }
        print(f"{runtime}: {record.summary()}: {'failed' if record.failed else 'passed'}")

    args.out.mkdir(parents=True, exist_ok=True)
    summary = {
        "cpu": cpu.summary(),
        "episodes": args.episodes,
        "split": args.split,
        "seconds": seconds,
        "commands": commands,
        "comparisons": comparisons,
    }
    (args.out / "navigation.json").write_text(json.dumps(summary, indent=2) + "\n")
    if args.records is not None:
        kept = [
            r
            for r in load_records(args.records)
            if not (r.cpu_kind == cpu.kind and r.runtime in args.runtimes)
        ]
        save_records(args.records, kept + records)
        print(f"records for {cpu.kind} -> {args.records}")


if __name__ == "__main__":
    main()
