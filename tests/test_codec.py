"""``vehicles.mavlink.codec`` encodes and decodes exactly as pymavlink does: the same frame bytes, the
same message objects down to their private fields, the same refusals, for every message type of
the dialect with random fields (zeros often, so that MAVLink 2's cut of trailing zeros and the
zero padding of short payloads are exercised)."""

from __future__ import annotations

import copy
import math
import struct
from typing import Literal

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M

from vehicles.mavlink import codec, signing

TYPES = sorted(M.mavlink_map.values(), key=lambda t: t.id)
_INT_BITS = {"int8_t": 8, "int16_t": 16, "int32_t": 32, "int64_t": 64}
_UINT_BITS = {"uint8_t": 8, "uint16_t": 16, "uint32_t": 32, "uint64_t": 64}


def _value(draw: st.DrawFn, kind: str) -> object:
    if kind in _UINT_BITS:
        return draw(st.sampled_from([0, 0, 1, 2 ** _UINT_BITS[kind] - 1]) | st.integers(0, 2 ** _UINT_BITS[kind] - 1))
    if kind in _INT_BITS:
        half = 2 ** (_INT_BITS[kind] - 1)
        return draw(st.sampled_from([0, 0, -1, -half]) | st.integers(-half, half - 1))
    if kind == "char":
        return draw(st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=3))
    assert kind in ("float", "double"), kind
    width: Literal[32, 64] = 32 if kind == "float" else 64
    return draw(st.sampled_from([0.0, -0.0, math.nan, math.inf]) | st.floats(width=width, allow_nan=False))


@st.composite
def messages(draw: st.DrawFn) -> M.MAVLink_message:
    msgtype = draw(st.sampled_from(TYPES))
    values: list[object] = []
    lengths = [msgtype.array_lengths[wire] for wire in msgtype.orders]  # array_lengths: wire order
    for kind, length in zip(msgtype.fieldtypes, lengths):
        if length and kind != "char":
            values.append([_value(draw, kind) for _ in range(length)])
        elif kind == "char":
            values.append(str(_value(draw, kind))[: max(1, length)].encode())
        else:
            values.append(_value(draw, kind))
    return msgtype(*values)


def _state(m: object) -> dict:
    """Everything of a message object, its header's fields included; NaN compared by its bits."""
    out = {}
    for k, v in vars(m).items():
        if isinstance(v, M.MAVLink_header):
            v = vars(v)
        elif isinstance(v, float):
            v = struct.pack("<d", v)
        elif isinstance(v, list):
            v = [struct.pack("<d", x) if isinstance(x, float) else x for x in v]
        out[k] = v
    return out


def _mav(sign: bool = False) -> M.MAVLink:
    mav = M.MAVLink(None, srcSystem=7, srcComponent=191)
    mav.seq = 42
    if sign:
        signing.enable(mav, bytes(range(32)), stamp=1000, link_id=1)
    return mav


@settings(max_examples=600, deadline=None)
@given(messages(), st.booleans())
def test_encode_is_pymavlinks_pack(msg: M.MAVLink_message, sign: bool) -> None:
    theirs, ours = copy.deepcopy(msg), copy.deepcopy(msg)
    try:
        expected = theirs.pack(_mav(sign))
    except struct.error:
        with pytest.raises(struct.error):
            codec.encode(ours, _mav(sign))
        return
    assert codec.encode(ours, _mav(sign)) == expected
    assert _state(ours) == _state(theirs)


@settings(max_examples=600, deadline=None)
@given(messages(), st.sampled_from(["as sent", "bad crc", "flipped", "short"]), st.booleans())
def test_decode_is_pymavlinks_decode(msg: M.MAVLink_message, damage: str, sign: bool) -> None:
    try:
        frame = bytearray(msg.pack(_mav(sign)))
    except struct.error:
        return  # a value its type cannot hold: nothing to decode
    if damage == "bad crc":
        frame[-1 - (M.MAVLINK_SIGNATURE_BLOCK_LEN if sign else 0)] ^= 0x5A
    elif damage == "flipped":
        frame[10] ^= 0x01
    elif damage == "short":
        frame = frame[:-1]
    results = []
    for decoder in (lambda mav, f: mav.decode(f), codec.decode):
        try:
            results.append(("message", _state(decoder(_mav(sign), bytearray(frame)))))
        except M.MAVError as refusal:
            results.append(("refused", refusal.message))
    assert results[0] == results[1]


def test_every_type_of_the_dialect_has_its_layout() -> None:
    assert set(codec.LAYOUTS) == set(M.mavlink_map)
    flat = [lay for lay in codec.LAYOUTS.values() if lay.wire_names is not None]
    assert len(flat) > 100  # most types take the fast encode; the rest go to pymavlink
