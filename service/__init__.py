"""The semantic-navigation server: value model, high-level policy, planner, sessions."""

__version__ = "0.1.0"
