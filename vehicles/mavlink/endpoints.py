"""A MAVLink end at a URL (``contracts.mavlink_url``): the UDP link or a byte stream.

What a companion computer or a ground station opens to reach an autopilot it did not start:
``udpin://`` listens and answers whoever talks, ``udpout://`` sends to the autopilot,
``tcpout://`` connects to its TCP server (SITL's 5760), ``tcpin://`` serves one, ``serial://``
opens the line.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink

from contracts.mavlink_url import MavlinkUrl
from vehicles.mavlink.link import PACK_BYTES, MavlinkLink
from vehicles.mavlink.streams import StreamLink


class Endpoint(Protocol):
    """What a MAVLink end offers, whatever carries it."""

    mav: mavlink.MAVLink
    """This end's codec (its system and component ids, its sequence numbers)."""

    @property
    def stats(self) -> object:
        """Its counters, for diagnostics."""
        ...

    def send(self, msg: mavlink.MAVLink_message) -> None: ...

    def flush(self) -> None: ...

    def in_flight(self) -> int:
        """Bytes flushed that have not reached the far end's socket yet."""
        ...

    def peer_in_flight(self) -> int:
        """Bytes the far end has written that have not reached this end's socket yet."""
        ...

    def receive_one(self, handle: Callable[[mavlink.MAVLink_message], None], timeout_s: float) -> bool: ...

    def close(self) -> None: ...


def open_endpoint(url: MavlinkUrl, system_id: int, component_id: int) -> MavlinkLink | StreamLink:
    """The end ``url`` names, open; ``OSError`` if it cannot be (nobody serving, no device)."""
    ids = (system_id, component_id)
    match url.scheme:
        case "udpin":
            return MavlinkLink(*ids, (url.host, url.port), None, pack_bytes=PACK_BYTES)
        case "udpout":
            return MavlinkLink(*ids, ("0.0.0.0", 0), (url.host, url.port), pack_bytes=PACK_BYTES)
        case "tcpout":
            return StreamLink(*ids, connect=(url.host, url.port))
        case "tcpin":
            return StreamLink(*ids, tcp=(url.host, url.port))
        case "serial":
            return StreamLink(*ids, serial=(url.device, url.baud))
