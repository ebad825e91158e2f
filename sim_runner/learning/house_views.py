"""The houses a learning stage draws its views from.

Frame sets for perception pretraining (perception.frames.FrameSpec), the semantic checks'
views (analysis.semantic_checks.CheckSettings) and the synthetic tours (tours.walker.TourConfig)
each take seeded views in the first houses of a split of the embedded simulator, with its
rooms' looks perturbed or not; HouseViews names those settings once and each stage adds its own.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class HouseViews:
    """split: the houses (one of sim_runner.nav_env.SPLITS, or "seeds:START:COUNT"); houses:
    the split's first this many houses (None: all of them); seed: the random seed of the views
    drawn in them; look_noise: the probability that a room looks like a random room type (the
    classic world's rooms); world: the houses' looks (sim_runner.embedded.WORLDS). A stage
    redeclares split with its own default."""

    split: str
    houses: int | None = None
    seed: int = 0
    look_noise: float = 0.0
    world: str = "classic"
