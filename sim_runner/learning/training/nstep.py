"""n-step returns of the tours' own driving: between TD(0) (n = 1) and Monte Carlo (n = the tour).

The trainer's ``nstep`` mode learns a state value, as TD(0) and Monte Carlo do, from

    y_i = r_i + g (1 - t_i) [ r_{i+1} + g (1 - t_{i+1}) [ ... + g (1 - t_j) V_target(s'_j) ] ]

with j = min(i + n - 1, the last transition of i's run): TD(0)'s step unrolled n times, the
rewards and terminals of the stream's own next transitions, then one bootstrap from the target
network at the after-frame of transition j. Short n leans on the network's estimates, long n on
the one tour that was driven; Monte Carlo (``mc``) never bootstraps and counts 0 past a stream's
end, where this bootstraps.

Transitions are ordered by stream, then time (``pseudo_labels.build_transitions``). A run is a
chain of rows where the next row is the same stream's and starts at the frame this one ends on
(before[i + 1] == after[i]); a subset or a resampled mix of transitions only shortens the
windows, it never joins two places that were not one step apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NStepData:
    """Per transition: the rewards' discounted sum over the window, the after-frame row the
    window ends on, and the factor of its bootstrap (0 once a terminal is reached)."""

    reward_sum: np.ndarray  # (M, C) float32
    boot_after: np.ndarray  # (M,) int64: rows into the input table
    boot_scale: np.ndarray  # (M, C) float32


def nstep_data(
    before: np.ndarray,
    after: np.ndarray,
    reward: np.ndarray,
    terminal: np.ndarray,
    stream: np.ndarray,
    gamma: float,
    n: int,
) -> NStepData:
    """The n-step windows of transitions ordered by stream, then time.

    before, after: (M,) rows of each transition's frames; reward, terminal: (M, C); stream:
    (M,) which tour-and-view stream each transition is in. n >= 1.
    """
    if int(n) < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    before = np.asarray(before, dtype=np.int64)
    after = np.asarray(after, dtype=np.int64)
    reward = np.asarray(reward, dtype=np.float64)
    terminal = np.asarray(terminal, dtype=np.float64)
    stream = np.asarray(stream, dtype=np.int64)
    m = len(after)
    shapes = (before.shape, stream.shape, (reward.shape[0],))
    if reward.ndim != 2 or terminal.shape != reward.shape or any(s != (m,) for s in shapes):
        raise ValueError(
            f"before {before.shape}, after {after.shape}, reward {reward.shape}, terminal "
            f"{terminal.shape} and stream {stream.shape} must have one row per transition"
        )
    if m == 0:
        empty = np.zeros(reward.shape, np.float32)
        return NStepData(reward_sum=empty, boot_after=after, boot_scale=empty.copy())
    idx = np.arange(m)
    linked = np.r_[(stream[1:] == stream[:-1]) & (before[1:] == after[:-1]), False]
    breaks = np.where(linked, m - 1, idx)
    run_end = np.minimum.accumulate(breaks[::-1])[::-1]  # the first break at or after i
    end = np.minimum(idx + int(n) - 1, run_end)  # (M,) the window's last transition
    total = np.zeros(reward.shape)
    scale = np.ones(reward.shape)
    for k in range(int(n)):
        at = np.minimum(idx + k, m - 1)
        inside = (idx + k <= end)[:, None]
        total += np.where(inside, scale * reward[at], 0.0)
        scale = np.where(inside, scale * gamma * (1.0 - terminal[at]), scale)
    return NStepData(
        reward_sum=total.astype(np.float32),
        boot_after=after[end],
        boot_scale=scale.astype(np.float32),
    )
