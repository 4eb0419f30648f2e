"""The time unit: every timestamp in a run is integer nanoseconds of simulated time."""

NS = 1_000_000_000
"""Nanoseconds per second."""
