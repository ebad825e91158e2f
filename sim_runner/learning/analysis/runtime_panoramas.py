"""The panoramas the server checks its model runtimes on, rendered from val houses.

A server started with ``VLV_RUNTIME=auto`` builds each runtime this CPU can run, scores a fixed
set of panoramas with each and with fp32 torch, and serves the fastest whose values agree. The
INT8 runtime takes its activation ranges from the first of these panoramas and is checked on
the rest. The set ships beside the default model; the ``runtime-panoramas`` command
(sim_runner.commands.runtime_panoramas) makes it again, or a new one from other houses:

    python -m sim_runner runtime-panoramas --split val --panoramas 32 \\
        --out service/model/default/runtime-panoramas.npz

Each panorama is 12 views, 30 degrees apart, from a random navigable place of a house, as the
robot takes them before it asks for a next goal. The file holds ``panoramas`` (N, 12, S, S, 3)
uint8 and a JSON ``manifest`` (split, seed, houses, camera).
"""

from __future__ import annotations

import math

import numpy as np
from tqdm import tqdm

from client.vocabulary import DIRECTIONS
from sim_runner.embedded import EmbeddedEnv


def render_panoramas(
    env: EmbeddedEnv, split: str, count: int, houses: int, seed: int = 0, progress: bool = False
) -> np.ndarray:
    """count panoramas, spread evenly over the first `houses` houses of split:
    (count, 12, h, w, 3) uint8, each from a uniformly random navigable place."""
    scenes = env.scenes(split)[:houses]
    if not scenes:
        raise ValueError(f"split {split!r} has no houses")
    rng = np.random.default_rng(seed)
    headings = [2.0 * math.pi * k / DIRECTIONS for k in range(DIRECTIONS)]
    out = []
    with tqdm(total=count, desc="panoramas", unit="pano", disable=not progress) as bar:
        for i in range(count):
            if i == 0 or scenes[i % len(scenes)] != scenes[(i - 1) % len(scenes)]:
                env.load(scenes[i % len(scenes)])
            p = env.sample_navigable(rng)
            out.append(np.stack([env.view(p, h).rgb for h in headings]))
            bar.update(1)
    return np.stack(out)
