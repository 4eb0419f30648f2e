"""Observation building, the actor, the per-agent process and CTDE training (later issues)."""
