"""MAVLink connection URLs, in the forms MAVSDK takes (``add_any_connection``).

- ``udpin://HOST:PORT``: listen on HOST:PORT; answer whoever sends (a GCS's usual end);
- ``udpout://HOST:PORT``: send to HOST:PORT from an ephemeral port;
- ``tcpin://HOST:PORT``: a TCP server on HOST:PORT;
- ``tcpout://HOST:PORT``: connect to a TCP server (ArduPilot SITL serves ``tcp:5760``);
- ``serial:///dev/ttyUSB0[:BAUD]``: a serial device, 57600 baud unless given.

``parse_url`` checks one completely and says what is wrong; ``MavlinkUrl.url`` writes it back.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from contracts.errors import ConfigError

Scheme = Literal["udpin", "udpout", "tcpin", "tcpout", "serial"]
SCHEMES: tuple[Scheme, ...] = ("udpin", "udpout", "tcpin", "tcpout", "serial")
DEFAULT_BAUD = 57600
BAUDS = (
    1200,
    2400,
    4800,
    9600,
    19200,
    38400,
    57600,
    115200,
    230400,
    460800,
    500000,
    576000,
    921600,
    1000000,
    1500000,
    2000000,
    3000000,
)
"""Rates a Linux serial line can be set to (termios' ``B*`` constants from 1200 up)."""
_HOST = re.compile(
    r"^(?:[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?)(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$"
)
_DEVICE = re.compile(r"^/[A-Za-z0-9._/+-]+$")


@dataclass(frozen=True)
class MavlinkUrl:
    """One parsed connection URL: a network end (``host``, ``port``) or a serial one
    (``device``, ``baud``)."""

    scheme: Scheme
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    @property
    def serial(self) -> bool:
        return self.scheme == "serial"

    @property
    def url(self) -> str:
        """The URL again, with the baud rate written out."""
        if self.serial:
            return f"serial://{self.device}:{self.baud}"
        return f"{self.scheme}://{self.host}:{self.port}"


def parse_url(text: str) -> MavlinkUrl:
    """The URL ``text``; ``ConfigError`` saying what is wrong with it."""
    if not isinstance(text, str):
        raise ConfigError(f"a MAVLink URL is a string, got {type(text).__name__}")
    scheme, sep, rest = text.partition("://")
    if not sep or scheme not in SCHEMES:
        raise ConfigError(f"{text!r} is not a MAVLink URL: expected one of " + ", ".join(f"{s}://" for s in SCHEMES))
    if scheme == "serial":
        return _serial(text, rest)
    host, colon, port = rest.rpartition(":")
    if not colon or not host:
        raise ConfigError(f"{text!r}: expected {scheme}://HOST:PORT")
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ConfigError(f"{text!r}: the port must be 1..65535, got {port!r}")
    if not _valid_host(host):
        raise ConfigError(f"{text!r}: {host!r} is not a host name or an IPv4 address")
    return MavlinkUrl(scheme, host=host, port=int(port))


def _serial(text: str, rest: str) -> MavlinkUrl:
    device, colon, baud = rest.rpartition(":")
    if not colon:
        device, baud = rest, str(DEFAULT_BAUD)
    if not _DEVICE.match(device) or ".." in device.split("/"):
        raise ConfigError(f"{text!r}: expected serial:///path/to/device[:BAUD], got device {device!r}")
    if not baud.isdigit() or int(baud) not in BAUDS:
        raise ConfigError(f"{text!r}: the baud rate must be one of {', '.join(map(str, BAUDS))}, got {baud!r}")
    return MavlinkUrl("serial", device=device, baud=int(baud))


def _valid_host(host: str) -> bool:
    parts = host.split(".")
    if len(parts) == 4 and all(p.isdigit() for p in parts):
        return all(int(p) <= 255 and (p == "0" or not p.startswith("0")) for p in parts)
    return len(host) <= 253 and bool(_HOST.match(host)) and not host.replace(".", "").isdigit()
