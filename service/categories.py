"""The object categories of ObjectGoal, in the Q-network's class order (no heavy imports)."""

CATEGORIES: tuple[str, ...] = ("bed", "chair", "couch", "dining_table", "toilet")
