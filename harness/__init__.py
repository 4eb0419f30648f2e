"""Scenario files, launcher and supervisor, clock, recorder, replay and the ``swarm`` CLI."""

__version__ = "0.1.0"
