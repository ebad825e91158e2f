"""Evaluation harness: simulators, episodes, the low-level agent loop, metrics and reports."""
