"""MAVLink connection URLs in MAVSDK's forms: each parses, writes itself back, and a bad one is
refused with the reason; any text at all gives a URL or a ConfigError, nothing else."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from contracts.errors import ConfigError
from contracts.mavlink_url import DEFAULT_BAUD, MavlinkUrl, parse_url


@pytest.mark.parametrize(
    "text, expected",
    [
        ("udpin://0.0.0.0:14550", MavlinkUrl("udpin", host="0.0.0.0", port=14550)),
        ("udpout://192.168.1.12:14540", MavlinkUrl("udpout", host="192.168.1.12", port=14540)),
        ("tcpout://127.0.0.1:5760", MavlinkUrl("tcpout", host="127.0.0.1", port=5760)),
        ("tcpin://localhost:5761", MavlinkUrl("tcpin", host="localhost", port=5761)),
        ("udpout://drone-3.field.lan:14550", MavlinkUrl("udpout", host="drone-3.field.lan", port=14550)),
        ("serial:///dev/ttyUSB0:57600", MavlinkUrl("serial", device="/dev/ttyUSB0", baud=57600)),
        ("serial:///dev/ttyACM0:921600", MavlinkUrl("serial", device="/dev/ttyACM0", baud=921600)),
        ("serial:///dev/pts/7", MavlinkUrl("serial", device="/dev/pts/7", baud=DEFAULT_BAUD)),
    ],
)
def test_each_form_parses_and_writes_itself_back(text: str, expected: MavlinkUrl) -> None:
    parsed = parse_url(text)
    assert parsed == expected and parse_url(parsed.url) == parsed


@pytest.mark.parametrize(
    "text, reason",
    [
        ("udp://0.0.0.0:14550", "not a MAVLink URL"),
        ("0.0.0.0:14550", "not a MAVLink URL"),
        ("udpin://0.0.0.0", "HOST:PORT"),
        ("udpin://:14550", "HOST:PORT"),
        ("udpin://0.0.0.0:0", "port must be 1..65535"),
        ("tcpout://127.0.0.1:70000", "port must be 1..65535"),
        ("tcpout://127.0.0.1:57a", "port must be"),
        ("udpout://256.1.1.1:14550", "not a host name"),
        ("udpout://bad_host:14550", "not a host name"),
        ("serial:///dev/ttyUSB0:12345", "baud rate"),
        ("serial://dev/ttyUSB0:57600", "device"),
        ("serial:///dev/../etc/passwd:57600", "device"),
    ],
)
def test_a_bad_url_is_refused_with_the_reason(text: str, reason: str) -> None:
    with pytest.raises(ConfigError, match=reason):
        parse_url(text)


@settings(max_examples=500, deadline=None)
@given(
    st.one_of(
        st.text(max_size=60),
        st.builds(
            lambda s, r: f"{s}://{r}",
            st.sampled_from(["udpin", "udpout", "tcpin", "tcpout", "serial"]),
            st.text(max_size=40),
        ),
    )
)
def test_any_text_is_a_url_that_writes_itself_back_or_a_config_error(text: str) -> None:

    try:
        parsed = parse_url(text)
    except ConfigError:
        return
    assert parse_url(parsed.url) == parsed
