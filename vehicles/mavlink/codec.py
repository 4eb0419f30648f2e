"""pymavlink's codec for unsigned MAVLink 2 frames, with each message type's tables computed once.

Every lockstep tick a vehicle encodes a dozen telemetry messages and its agent decodes them.
pymavlink's ``MAVLink_message._pack`` and ``MAVLink.decode`` redo per message what depends only
on its type (field order, array layout, string fields), build a header object to pack it, and
check signing branch by branch. ``encode`` and ``decode`` here do the same work with those
tables ready: the same bytes, and the same message objects down to their private fields
(``tests/test_codec.py`` compares both over every message type of the dialect, with random
fields). Anything they do not cover goes to pymavlink as it is: a signed frame or a signing
codec, a message type with arrays or strings (encode), an unknown message id, a bad CRC (its
own refusal).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

_CRC = struct.Struct("<H")


def _crc(buf: bytes) -> int:
    """MAVLink's CRC-16/MCRF4XX of ``buf``, as pymavlink computes it: fastcrc's when pymavlink
    has it (without pymavlink's wrapper object), else pymavlink's own."""
    fast = mavlink.mcrf4xx
    return fast(buf, 0xFFFF) if fast is not None else mavlink.x25crc(buf).crc


@dataclass(frozen=True)
class _Layout:
    """What pymavlink derives from a message type on every call."""

    msgtype: type[mavlink.MAVLink_message]
    crc_extra: bytes
    unpacker: struct.Struct
    orders: tuple[int, ...] | None
    """Flat types (no arrays): the index in the unpacked tuple of each field, in declared order."""
    arrays: tuple[tuple[int, int], ...]
    """Types with arrays: (first index in the unpacked tuple, length) of each field."""
    strings: bool
    """Some field unpacks to bytes (a char field): its trailing NULs are cut."""
    wire_names: tuple[str, ...] | None
    """Flat types without strings: the fields in wire order (what ``encode`` packs); else None."""
    template: dict | None
    """Flat types without strings: what the type's ``__init__`` sets besides the fields and what
    ``decode`` sets (its attributes do not depend on the field values); else None."""


def _layout(msgtype: type[mavlink.MAVLink_message]) -> _Layout:
    lengths, orders = msgtype.lengths, msgtype.orders
    flat = sum(lengths) == len(lengths)
    strings = any(code in msgtype.unpacker.format for code in "sc")
    simple = flat and not strings
    return _Layout(
        msgtype=msgtype,
        crc_extra=bytes((msgtype.crc_extra,)),
        unpacker=msgtype.unpacker,
        orders=tuple(orders) if flat else None,
        arrays=() if flat else tuple((sum(lengths[:order]), lengths[order]) for order in orders),
        strings=strings,
        wire_names=tuple(msgtype.ordered_fieldnames) if simple else None,
        template=_template(msgtype) if simple else None,
    )


_SET_BY_DECODE = frozenset({"_signed", "_msgbuf", "_payload", "_crc", "_header"})


def _template(msgtype: type[mavlink.MAVLink_message]) -> dict:
    """The attributes a plain type's ``__init__`` sets that are neither fields nor set by ``decode``."""
    proto = msgtype(*[0] * len(msgtype.fieldnames))
    return {k: v for k, v in vars(proto).items() if k not in msgtype.fieldnames and k not in _SET_BY_DECODE}


LAYOUTS: dict[int, _Layout] = {msg_id: _layout(t) for msg_id, t in mavlink.mavlink_map.items()}


def decode(mav: mavlink.MAVLink, frame: bytearray) -> mavlink.MAVLink_message:
    """``mav.decode(frame)`` of one whole MAVLink 2 frame (as ``vehicles.mavlink.link.v2_frames`` cuts
    them): the same message, or the same ``MAVError``."""
    layout = LAYOUTS.get(frame[7] | frame[8] << 8 | frame[9] << 16)
    if frame[2] or mav.signing.secret_key is not None or layout is None or frame[1] != len(frame) - 12:
        return mav.decode(frame)
    crc = frame[-2] | frame[-1] << 8
    if _crc(bytes(frame[1:-2]) + layout.crc_extra) != crc:
        return mav.decode(frame)  # its refusal, word for word
    size = layout.unpacker.size
    payload = frame[10:-2]
    if len(payload) < size:
        payload += bytes(size - len(payload))
    fields = _fields(layout, layout.unpacker.unpack(payload[:size]))
    if layout.template is not None:  # its __init__ only stores: the object made without the call
        m = object.__new__(layout.msgtype)
        m.__dict__.update(layout.template)
        m.__dict__.update(zip(layout.msgtype.fieldnames, fields))
    else:
        try:
            m = layout.msgtype(*fields)
        except Exception:  # noqa: BLE001 - pymavlink's own words for it
            return mav.decode(frame)
    m._signed = False
    m._msgbuf = frame
    m._payload = frame[6:-2]  # sic: pymavlink's offset, kept so that the objects are the same
    m._crc = crc
    m._header = mavlink.MAVLink_header(layout.msgtype.id, 0, frame[3], frame[1], frame[4], frame[5], frame[6])
    return m


def _fields(layout: _Layout, t: tuple) -> list:
    if layout.orders is not None:
        fields = [t[i] for i in layout.orders]
    else:
        fields = [
            t[tip] if length == 1 or isinstance(t[tip], bytes) else list(t[tip : tip + length])
            for tip, length in layout.arrays
        ]
    if layout.strings:
        fields = [f.rstrip(b"\x00") if isinstance(f, bytes) else f for f in fields]
    return fields


def encode(msg: mavlink.MAVLink_message, mav: mavlink.MAVLink) -> bytes:
    """``msg.pack(mav)``: the same frame, and ``msg`` left as pymavlink leaves it (its header,
    payload, buffer and CRC); ``struct.error`` where pymavlink raises it."""
    layout = LAYOUTS.get(msg.id)
    if layout is None or layout.wire_names is None or mav.signing.sign_outgoing or type(msg) is not layout.msgtype:
        return msg.pack(mav)
    full = layout.unpacker.pack(*[getattr(msg, name) for name in layout.wire_names])
    payload = full.rstrip(b"\x00") or full[:1]  # MAVLink 2 cuts trailing zeros, keeping one byte
    header = mavlink.MAVLink_header(msg.id, 0, 0, len(payload), mav.seq, mav.srcSystem, mav.srcComponent)
    buf = header.pack() + payload  # pymavlink's own header bytes
    crc = _crc(buf[1:] + layout.crc_extra)
    frame = buf + _CRC.pack(crc)
    msg._payload, msg._header, msg._crc, msg._msgbuf = payload, header, crc, bytearray(frame)
    return frame
