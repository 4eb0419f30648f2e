"""Each persona held to its firmware (issue 30, part 3): the conformance dialogues
(tests/conformance/dialogues.py) spoken with the emulator's persona, compared field by field with
the transcript of the same dialogues with the real firmware (tests/conformance/transcripts/,
made by ``python -m tests.conformance.record`` with PX4 SITL or ArduCopter SITL), by the rules of
tests/conformance/rules.py. docs/personas.md ("Conformance") has the table.

With ``PX4_SITL`` or ``ARDUPILOT_SITL`` set, the firmware is also spoken with again, and must
still answer as its transcript says (the ``px4`` and ``sitl`` markers)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.conformance.dialogues import ARDUPILOT, DIALOGUES, PX4, converse
from tests.conformance.record import transcript_path
from tests.conformance.rules import RULES, Differs, Exact, Finding, Within, compare
from tests.conformance.vehicles import firmware, persona

FAMILIES = (PX4, ARDUPILOT)
PERSONAS_DOC = Path(__file__).resolve().parent.parent / "docs" / "personas.md"


def transcript(family: str) -> dict:
    return json.loads(transcript_path(family).read_text())


def _report(findings: list[Finding]) -> str:
    return "\n".join(f"  {f.field}: persona {f.persona!r}, firmware {f.firmware!r} ({f.rule})" for f in findings)


@pytest.fixture(scope="module", params=FAMILIES)
def spoken(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, dict]:
    """Every dialogue with the persona of one family, once for the module."""
    family = request.param
    log = tmp_path_factory.mktemp(family) / "vehicle.log"
    with persona(family, log) as url:
        return family, converse(url, family)


CONVERSATION_S = 900
"""pytest's limit for a whole conversation (the 13 dialogues take 4-7 minutes, the firmware's
longest; the default limit is 300 s)."""


@pytest.mark.slow
@pytest.mark.timeout(CONVERSATION_S)
def test_the_persona_answers_as_its_firmwares_transcript(spoken: tuple[str, dict]) -> None:
    family, observed = spoken
    findings = compare(family, observed, transcript(family)["dialogues"])
    failed = [f for f in findings if f.failed]
    assert not failed, f"{family} persona against its firmware:\n{_report(failed)}"
    assert {f.field.split(".")[0] for f in findings} == set(DIALOGUES)


@pytest.mark.parametrize("family", FAMILIES)
def test_each_transcript_has_every_dialogue_and_says_what_it_was_made_from(family: str) -> None:
    record = transcript(family)
    assert set(record["dialogues"]) == set(DIALOGUES)
    assert record["firmware"] and record["command"].startswith("python -m tests.conformance.record")


@pytest.mark.parametrize("family", FAMILIES)
def test_the_transcript_names_the_release_the_persona_claims(family: str) -> None:
    """Which firmware version each persona follows, tested against that version."""
    from vehicles.autopilot.personas import persona as persona_of

    recorded = transcript(family)["dialogues"]["autopilot_version"]
    firmware_version = persona_of(family).firmware
    assert recorded["version"] == list(firmware_version.version[:2])
    assert recorded["version_type"] == firmware_version.version_type


def test_the_rules_can_fail() -> None:
    """Each rule says no where it must: a field without a rule, a different value, out of tolerance."""
    assert Finding("x.y", 1, 2, None).failed
    assert Finding("x.y", 1, 2, Exact()).failed and not Finding("x.y", 2, 2, Exact()).failed
    assert Finding("x.y", 1.0, 1.5, Within(0.3)).failed and not Finding("x.y", 1.0, 1.2, Within(0.3)).failed
    assert not Finding("x.y", 1, 2, Differs("why")).failed
    persona_side = {"heartbeat": {"autopilot": 12, "new_field": 1}}
    firmware_side = {"heartbeat": {"autopilot": 3}}
    failed = {f.field for f in compare(PX4, persona_side, firmware_side) if f.failed}
    assert failed == {"heartbeat.autopilot", "heartbeat.new_field"}  # a field the firmware lacks fails too


@pytest.mark.parametrize("family", FAMILIES)
def test_every_difference_has_its_reason_in_docs_personas(family: str) -> None:
    """The table in docs/personas.md lists every dialogue and every reason the rules give."""
    text = PERSONAS_DOC.read_text()
    assert "## Conformance" in text
    section = text.split("## Conformance", 1)[1]
    for dialogue in DIALOGUES:
        assert f"`{dialogue}`" in section, dialogue
    for _, rule in RULES[family]:
        if isinstance(rule, Differs):
            assert f"- {rule.why}." in section, rule.why


@pytest.mark.px4
@pytest.mark.slow
@pytest.mark.timeout(CONVERSATION_S)
def test_px4_sitl_still_answers_as_its_transcript(tmp_path: Path) -> None:
    _still_as_recorded(PX4, tmp_path)


@pytest.mark.sitl
@pytest.mark.slow
@pytest.mark.timeout(CONVERSATION_S)
def test_arducopter_sitl_still_answers_as_its_transcript(tmp_path: Path) -> None:
    _still_as_recorded(ARDUPILOT, tmp_path)


def _still_as_recorded(family: str, workdir: Path) -> None:
    """The firmware against its own transcript, by the rules a persona's Exact and Within fields
    follow (what a persona is held to must hold of the firmware itself, run to run)."""
    with firmware(family, workdir) as url:
        observed = converse(url, family)
    recorded = transcript(family)["dialogues"]
    findings = [f for f in compare(family, observed, recorded) if not isinstance(f.rule, Differs)]
    failed = [f for f in findings if f.failed and not f.field.startswith("parameters.")]
    assert not failed, _report(failed)
