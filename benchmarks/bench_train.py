"""Benchmark value learning on this CPU: training steps/s and feature extraction.

    python benchmarks/bench_train.py [--input-size 96] [--seconds 8] [--threads 1 2]
        [--json benchmarks/results/train.json]

For the shipped input size, in one process on random inputs (weights do not change the cost):

1. *frozen trunk* (the shipped pipeline): double-DQN steps/s of the Q-network head on cached
   trunk features, batch 16 (the paper's) and 64;
2. *end to end* (the paper's setting, fine-tuning the whole ResNet-18): double-DQN steps/s of
   the full network on images, batch 16 -- the baseline the frozen trunk is compared with;
3. trunk feature extraction, images/s (each frame once, batch 64), and the inverse model's
   training steps/s (batch 64).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from service.model.qnetwork import QNetwork
from sim_runner.learning.labels.inverse_model import InverseModel
from sim_runner.learning.training.qlearning import HeadOnly, QConfig, QTrainer, head_parameters


def rate(fn: Callable[[], None], seconds: float, warmup: int = 3) -> float:
    """Calls per second of fn over about `seconds` (after warm-up calls)."""
    for _ in range(warmup):
        fn()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        fn()
        n += 1
    return n / (time.perf_counter() - t0)


def transitions(rows: int, m: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    before = rng.integers(0, rows - 1, m)
    reward = (rng.random((m, 5)) < 0.05).astype(np.float32)
    return {
        "before": before,
        "after": before + 1,
        "action": rng.integers(0, 3, m),
        "reward": reward,
        "terminal": reward,
    }


def head_steps(net: QNetwork, batch: int, seconds: float) -> float:
    fh, fw = net.feature_size
    table = torch.randn(4096, 512, fh, fw).half()
    config = QConfig(batch_size=batch, steps=10**9, log_every=10**6, target_sync=1000)
    trainer = QTrainer(HeadOnly(net), table, transitions(4096, 4000), config, head_parameters(net))
    return rate(lambda: _one_step(trainer), seconds)


def full_steps(net: QNetwork, batch: int, seconds: float) -> float:
    h, w = net.input_size
    table = torch.randn(256, 3, h, w)
    config = QConfig(batch_size=batch, steps=10**9, log_every=10**6, target_sync=1000)
    trainer = QTrainer(net, table, transitions(256, 250), config)
    return rate(lambda: _one_step(trainer), seconds, warmup=1)


def _one_step(trainer: QTrainer) -> None:
    batch = torch.randint(len(trainer.data["before"]), (trainer.config.batch_size,))
    loss, _ = trainer.loss_on(batch)
    trainer.optimizer.zero_grad(set_to_none=True)
    loss.backward()
    trainer.optimizer.step()


@torch.inference_mode()
def extraction(net: QNetwork, seconds: float) -> float:
    x = torch.randn(64, 3, *net.input_size)
    return 64 * rate(lambda: net.trunk(x), seconds, warmup=1)


def inverse_steps(net: QNetwork, seconds: float) -> float:
    fh, fw = net.feature_size
    model = InverseModel((512, fh, fw))
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    f0, f1 = torch.randn(64, 512, fh, fw), torch.randn(64, 512, fh, fw)
    target = torch.randint(3, (64,))

    def step() -> None:
        loss = torch.nn.functional.cross_entropy(model(f0, f1), target)
        opt.zero_grad()
        loss.backward()
        opt.step()

    return rate(step, seconds)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--input-size", type=int, default=96)
    p.add_argument("--seconds", type=float, default=8.0)
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--json", type=Path, default=Path("benchmarks/results/train.json"))
    args = p.parse_args()
    rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        torch.manual_seed(0)
        net = QNetwork((args.input_size, args.input_size))
        row = {
            "threads": threads,
            "head_b16_steps_s": head_steps(net, 16, args.seconds),
            "head_b64_steps_s": head_steps(net, 64, args.seconds),
            "full_b16_steps_s": full_steps(net, 16, args.seconds),
            "extract_img_s": extraction(net, args.seconds),
            "inverse_b64_steps_s": inverse_steps(net, args.seconds),
        }
        row["head_over_full_b16"] = row["head_b16_steps_s"] / row["full_b16_steps_s"]
        rows.append(row)
        print(
            f"threads {threads}: head b16 {row['head_b16_steps_s']:.0f} steps/s, b64 "
            f"{row['head_b64_steps_s']:.0f}; full network b16 {row['full_b16_steps_s']:.2f} "
            f"steps/s (head/full {row['head_over_full_b16']:.0f}x); extraction "
            f"{row['extract_img_s']:.0f} img/s; inverse b64 {row['inverse_b64_steps_s']:.0f} "
            "steps/s"
        )
    result = {
        "machine": f"{platform.machine()} {platform.processor() or platform.system()}",
        "torch": torch.__version__,
        "input_size": args.input_size,
        "rows": rows,
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
