"""Make a firmware's transcript of the conformance dialogues: the fixture that CI holds the
persona to (tests/test_conformance.py), regenerated on purpose like the golden recordings.

    PX4_SITL=/path/to/build/px4_sitl_default python -m tests.conformance.record px4 --source "v1.16.2 (54f0455ffc)"
    ARDUPILOT_SITL=/path/to/arducopter python -m tests.conformance.record ardupilot --source "master 6a8c9b91f2"

PX4 SITL flies its SIH quadrotor (airframe 10040), ArduCopter SITL its built-in quad, both homed
at PX4 SITL's default home. The transcript is written to ``tests/conformance/transcripts/FAMILY.json``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import tempfile
from pathlib import Path

from tests.conformance.dialogues import ARDUPILOT, PX4, converse
from tests.conformance.vehicles import firmware

TRANSCRIPTS = Path(__file__).with_name("transcripts")
FIRMWARE = {PX4: "PX4 SITL (px4_sitl_default) on SIH, airframe 10040", ARDUPILOT: "ArduCopter SITL, --model quad"}


def transcript_path(family: str) -> Path:
    return TRANSCRIPTS / f"{family}.json"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("family", choices=(PX4, ARDUPILOT))
    parser.add_argument("--source", required=True, help="the firmware's release and commit, for the record")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp, firmware(args.family, Path(tmp)) as url:
        dialogues = converse(url, args.family)
    record = {
        "firmware": f"{FIRMWARE[args.family]}, {args.source}",
        "recorded": datetime.date.today().isoformat(),
        "command": f"python -m tests.conformance.record {args.family} --source {args.source!r}",
        "dialogues": dialogues,
    }
    path = transcript_path(args.family)
    path.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    print(f"-> {path}")


if __name__ == "__main__":
    main()
