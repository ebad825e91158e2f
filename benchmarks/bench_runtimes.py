"""Every model runtime on this CPU: raw images/s per input size, and agreement with fp32.

Raw: images/s of ``runtime.predict`` in this process on one preprocessed 12-image panorama
(the untrained network at each size; weights do not change the cost), for torch, onnx, bf16
(both ways: a bf16 copy of the weights, and autocast) and int8: each runtime alone for
--seconds, in turn, over --passes passes (the order reversed every other pass), the median
pass kept and the spread printed.

Agreement: the shipped model on panoramas rendered fresh from val houses (a seed the shipped
runtime panoramas did not use, so the INT8 calibration images are not among them): the largest
value difference from fp32 torch, and the share of (panorama, class) pairs with the same best of
12 directions (the old value-level bar, 0.02 and 97%, reported, no longer deciding); then
``auto``'s decision check on the shipped situations (the same decision, the ranking kept), what
it chooses here, and why.

    python benchmarks/bench_runtimes.py [--sizes 96 128 224] [--panoramas 48] [--seconds 2]
        [--passes 3] [--json benchmarks/results/runtimes.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from service.inference.runtimes.agreement import agreement, load_panoramas
from service.inference.runtimes.auto import select_runtime
from service.inference.runtimes.build import make_runtime
from service.inference.runtimes.cpu import cpu_info
from service.inference.runtimes.int8 import RANGE_PANORAMAS, Int8Runtime
from service.inference.runtimes.torch_cpu import Bf16Runtime
from service.model import load_checkpoint, preprocess, untrained_model, values
from service.model.checkpoint import DEFAULT_CHECKPOINT
from sim_runner.embedded import EmbeddedEnv
from sim_runner.learning.analysis.runtime_panoramas import render_panoramas

RUNTIMES = ("torch", "onnx", "bf16-weights", "bf16-autocast", "int8")


def build(name: str, model, metadata, threads: int, calibration: np.ndarray):
    if name.startswith("bf16-"):
        return Bf16Runtime(model, metadata, threads, mode=name.split("-", 1)[1])
    if name == "int8":
        return Int8Runtime(model, metadata, threads, calibration)
    return make_runtime(name, model, metadata, threads)


def rate(runtime, batch: np.ndarray, seconds: float) -> float:
    runtime.predict(batch)
    calls, t0 = 0, time.perf_counter()
    while calls < 3 or time.perf_counter() - t0 < seconds:
        runtime.predict(batch)
        calls += 1
    return calls * len(batch) / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[96, 128, 224])
    parser.add_argument("--panoramas", type=int, default=48, help="val panoramas to check on")
    parser.add_argument("--seed", type=int, default=1, help="seed of their places")
    parser.add_argument("--seconds", type=float, default=2.0, help="per runtime and pass")
    parser.add_argument("--passes", type=int, default=3, help="timing passes (median kept)")
    parser.add_argument("--threads", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--json", type=Path, default=Path("benchmarks/results/runtimes.json"))
    args = parser.parse_args()

    shipped = load_panoramas()
    calibration = shipped[:RANGE_PANORAMAS].reshape(-1, *shipped.shape[2:])
    raw: dict[str, dict[str, float]] = {}
    passes: dict[str, dict[str, list[float]]] = {}
    for side in tqdm(args.sizes, desc="raw speed"):
        model, metadata = untrained_model((side, side))
        batch = preprocess(list(shipped[-1]), (side, side), metadata.mean, metadata.std)
        runtimes = {n: build(n, model, metadata, args.threads, calibration) for n in RUNTIMES}
        # Each runtime alone for `seconds`, in turn, the order reversed every other pass: the
        # machine's speed drifts, and the median of the passes follows it less than one pass.
        rates: dict[str, list[float]] = {n: [] for n in RUNTIMES}
        for k in range(args.passes):
            for name in RUNTIMES if k % 2 == 0 else RUNTIMES[::-1]:
                rates[name].append(rate(runtimes[name], batch, args.seconds))
        raw[str(side)] = {n: float(np.median(r)) for n, r in rates.items()}
        passes[str(side)] = rates

    env = EmbeddedEnv()
    fresh = render_panoramas(env, "val", args.panoramas, houses=20, seed=args.seed, progress=True)
    model, metadata = load_checkpoint(DEFAULT_CHECKPOINT)
    m = metadata
    x = preprocess(list(fresh.reshape(-1, *fresh.shape[2:])), m.input_size, m.mean, m.std)
    shape = (len(fresh), fresh.shape[1], len(m.classes))
    reference = values(make_runtime("torch", model, m, args.threads).predict(x)).reshape(shape)
    agree = {}
    for name in tqdm(RUNTIMES, desc="agreement"):
        got = values(build(name, model, m, args.threads, calibration).predict(x)).reshape(shape)
        a = agreement(reference, got)
        agree[name] = {**a.to_dict(), "passes": a.passes()}
    _, selection = select_runtime(model, m, args.threads)

    cpu = cpu_info().summary()
    print(f"CPU: {cpu['name']}, flags {', '.join(cpu['flags'])}; {args.threads} threads")
    print(f"raw images/s, median of {args.passes} passes (slowest-fastest):")
    print("| input | " + " | ".join(RUNTIMES) + " |")
    print("|---|" + "---|" * len(RUNTIMES))
    for side, row in raw.items():
        spread = [
            f"{row[n]:.0f} ({min(passes[side][n]):.0f}-{max(passes[side][n]):.0f})"
            for n in RUNTIMES
        ]
        print(f"| {side} | " + " | ".join(spread) + " |")
    print(f"\nAgreement with fp32 torch, shipped model, {len(fresh)} fresh val panoramas:")
    print("| runtime | max abs diff | same best direction | passes the value bar |")
    print("|---|---|---|---|")
    for name, a in agree.items():
        print(f"| {name} | {a['max_abs_diff']:.4f} | {a['best_agreement']:.1%} | {a['passes']} |")
    print(f"\nDecisions against fp32 on the {selection.situations} shipped situations:")
    print("| runtime | same decision | ranking kept | navigation here | passes |")
    print("|---|---|---|---|---|")
    for c in selection.candidates:
        if c.decisions is not None:
            d = c.decisions
            line = f"| {c.name} | {d.same_decision:.0%} | {d.ranking:.0%} | {c.navigation} |"
            print(f"{line} {c.passed} |")
    print(f"\nauto: {selection.reason} ({selection.seconds:.1f} s)")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    result = {
        "cpu": cpu,
        "threads": args.threads,
        "torch": torch.__version__,
        "raw_images_per_s": raw,
        "raw_passes": passes,
        "agreement": agree,
        "panoramas": {"split": "val", "count": len(fresh), "seed": args.seed},
        "auto": selection.to_dict(),
    }
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
