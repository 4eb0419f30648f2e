"""The project's one exception hierarchy."""

from __future__ import annotations


class HarnessError(Exception):
    """Base of every error the harness, the vehicles and the agents raise on purpose."""


class ConfigError(HarnessError):
    """A configuration (command line, scenario, parameter) is invalid; the message says why."""


class ProcessError(HarnessError):
    """A child process failed to start, stopped unexpectedly or did not stop."""


class LinkTimeout(HarnessError):
    """An expected MAVLink message did not arrive in time."""
