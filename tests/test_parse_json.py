"""``contracts.messages.parse_json`` (orjson) reads every document ``json.dumps`` writes exactly
as ``json.loads`` reads it, float for float; what it refuses that ``json.loads`` took (NaN,
numbers past a double, lone surrogates, deep nesting) is a clean ``ValueError`` at the edge."""

from __future__ import annotations

import json
import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from contracts.messages import parse_json

SCALARS = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**63), max_value=2**63 - 1)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=20)
)
DOCUMENTS = st.recursive(
    SCALARS,
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=8), inner, max_size=6),
    max_leaves=40,
)


def _same(a: object, b: object) -> bool:
    """Equal, of the same types all the way down, floats bit for bit (-0.0 is not 0.0)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, float) and isinstance(b, float):
        return struct.pack("<d", a) == struct.pack("<d", b)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return list(a) == list(b) and all(_same(a[k], b[k]) for k in a)

    return a == b


@settings(max_examples=400, deadline=None)
@given(DOCUMENTS, st.booleans(), st.booleans())
def test_every_document_json_writes_reads_back_as_json_reads_it(doc: object, sort: bool, ascii: bool) -> None:
    text = json.dumps(doc, sort_keys=sort, ensure_ascii=ascii, separators=(",", ":") if sort else None)
    assert _same(parse_json(text.encode()), json.loads(text))
    assert _same(parse_json(text), json.loads(text))


@settings(max_examples=300, deadline=None)
@given(
    st.from_regex(r"\A-?(0|[1-9][0-9]{0,25})(\.[0-9]{1,25})?([eE][+-]?[0-9]{1,3})?\Z", fullmatch=True),
)
def test_any_decimal_number_reads_as_the_nearest_double_as_json_reads_it(number: str) -> None:
    """Numbers that a sender other than ``json.dumps`` may write: long mantissas, exponents."""
    expected = json.loads(number)
    if isinstance(expected, float) and math.isinf(expected):
        with pytest.raises(ValueError):
            parse_json(number)
    elif isinstance(expected, int) and not -(2**63) <= expected < 2**64:
        assert parse_json(number) == float(expected)  # past 64 bits: a float, never an int
    else:
        assert _same(parse_json(number), expected)


@pytest.mark.parametrize(
    "payload",
    [b"NaN", b"[Infinity]", b"1e400", b'"\\ud800"', b"[" * 5000, b"\xef\xbb\xbf{}", b"\xff", b"{}x", b""],
)
def test_what_json_dumps_never_writes_is_refused_as_a_value_error(payload: bytes) -> None:
    with pytest.raises(json.JSONDecodeError):
        parse_json(payload)
