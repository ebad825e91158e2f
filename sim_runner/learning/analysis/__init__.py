"""Probes and maps: what a trained value says."""
