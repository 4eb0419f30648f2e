"""Indices of the plant's state array ``(*batch, 3 slots, 6 channels)`` (``vehicles.dynamics.plant``)."""

from __future__ import annotations


class Ch:
    """Channel indices."""

    TILT_N, TILT_E, LAT_N, LAT_E, VERT, YAW = range(6)
    TILT = slice(0, 2)
    LAT = slice(2, 4)
    COUNT = 6


class Tilt:
    F, RATE, ANGLE = 0, 1, 2


class Lateral:
    VEL, POS = 0, 1


class Vertical:
    F, VEL, ALT = 0, 1, 2


class Yaw:
    RATE, ANGLE = 0, 1


SLOTS = 3
"""State slots per channel."""
