"""Scenario files, launcher and supervisor, clock, recorder, replay and the ``swarm`` CLI."""
