"""MAVLink 2 message signing on a link, as PX4 and ArduPilot do it.

A key is 32 secret bytes (a key file holds them raw, or as 64 hexadecimal digits). Once a link
has a key, every frame it sends is signed, and it takes a frame only when its signature is good
and its timestamp is newer than the last one of the same stream (link id, system, component):
an unsigned frame, a forged one and a replayed one are refused and counted (``LinkStats``). As in
the firmwares, RADIO_STATUS (what a radio modem injects) may come unsigned. A SETUP_SIGNING
addressed to the vehicle sets the key (all zeros: signing off); once signing is on, only a signed
one is taken, since an unsigned frame never gets that far.

Timestamps count 10 us since 2015-01-01 (the MAVLink convention). A link's first one is
``timestamp(now_ns)``: ``EPOCH`` plus the simulated time, so a lockstep run signs the same bytes
every time.
"""

from __future__ import annotations

import hashlib
import re
import time
import types
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from contracts.errors import ConfigError

KEY_BYTES = 32
UNIX_2015_NS = 1_420_070_400 * 10**9
EPOCH = 11 * 365 * 24 * 3600 * 100_000 + 3 * 24 * 3600 * 100_000
"""2026-01-01 in signing timestamp units (10 us since 2015-01-01): a run's t = 0."""
UNSIGNED_OK = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})
"""What a signing link still takes unsigned (as ArduPilot's and PX4's accept_unsigned_callback)."""


def load_key(path: Path) -> bytes:
    """The 32 bytes of a key file (raw, or 64 hex digits); ``ConfigError`` naming the file otherwise."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"signing key {path}: cannot read: {exc.strerror}") from None
    text = data.decode("ascii", errors="replace").strip()
    if re.fullmatch(r"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text)
    if len(data) == KEY_BYTES:
        return data
    raise ConfigError(f"signing key {path}: expected 32 bytes or 64 hexadecimal digits, got {len(data)} bytes")


def timestamp(now_ns: int) -> int:
    """The signing timestamp of simulated time ``now_ns`` (lockstep: the same in every run)."""
    return EPOCH + now_ns // 10_000


def wall_timestamp() -> int:
    """The signing timestamp of now on the wall clock (a real autopilot's is its GPS time)."""
    return (time.time_ns() - UNIX_2015_NS) // 10_000


def enable(mav: mavlink.MAVLink, key: bytes, stamp: int, link_id: int = 0) -> None:
    """Sign what ``mav`` sends with ``key``, from timestamp ``stamp`` on, and take only frames
    signed with it (and UNSIGNED_OK)."""
    if len(key) != KEY_BYTES:
        raise ValueError(f"a signing key has {KEY_BYTES} bytes, got {len(key)}")
    s = mav.signing
    s.secret_key = bytes(key)
    s.sign_outgoing = True
    s.link_id = link_id
    s.timestamp = max(s.timestamp, stamp)
    s.allow_unsigned_callback = lambda _mav, msg_id: msg_id in UNSIGNED_OK
    s.stream_timestamps = {}
    mav.check_signature = types.MethodType(check_signature, mav)


NEW_STREAM_S = 60
"""A stream not heard before is taken if its timestamp is at most this far behind ours."""


def check_signature(mav: mavlink.MAVLink, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """The signature of a received frame, as MAVLink's C library checks it: the signature first,
    then the timestamp (newer than the stream's last; a new stream's at most NEW_STREAM_S behind
    ours), so that a forged frame cannot move a stream's timestamp (pymavlink's own check does
    it the other way round)."""
    s = mav.signing
    assert s.secret_key is not None
    digest = hashlib.sha256(s.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if digest != bytes(msgbuf[-6:]):
        return False
    stamp = int.from_bytes(msgbuf[-12:-6], "little")
    stream = (msgbuf[-13], src_system, src_component)
    last = s.stream_timestamps.get(stream)
    if (last is not None and stamp <= last) or (last is None and stamp + NEW_STREAM_S * 100_000 < s.timestamp):
        return False
    s.stream_timestamps[stream] = stamp
    s.timestamp = max(s.timestamp, stamp)
    return True


def disable(mav: mavlink.MAVLink) -> None:
    s = mav.signing
    s.secret_key, s.sign_outgoing, s.allow_unsigned_callback = None, False, None


def signing(mav: mavlink.MAVLink) -> bool:
    return mav.signing.secret_key is not None
