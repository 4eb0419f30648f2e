"""MAVProxy (a test dependency) against a vehicle process, driven through its stdin as a user types:
the parameters downloaded at once, a 2-waypoint mission loaded from a QGC WPL file and flown."""

from __future__ import annotations

from pathlib import Path

import pytest

from contracts.geo import Home
from harness.ground.mavproxy import mavproxy_and_vehicle

pytestmark = pytest.mark.slow
HOME = Home()


def wpl(persona: str) -> str:
    """Takeoff to 5 m, waypoints 10 m north and then 10 m east, land; as MAVProxy's ``wp save``
    writes it (ArduPilot's list starts with home)."""
    north, _, _ = HOME.to_global(10.0, 0.0, 0.0)
    _, east, _ = HOME.to_global(10.0, 10.0, 0.0)
    rows = [
        (22, 0.0, 0.0, 5.0),
        (16, north, HOME.lon_deg, 5.0),
        (16, north, east, 5.0),
        (21, 0.0, 0.0, 0.0),
    ]
    lines = ["QGC WPL 110"]
    if persona == "ardupilot":
        lines.append(f"0\t1\t0\t16\t0\t0\t0\t0\t{HOME.lat_deg}\t{HOME.lon_deg}\t{HOME.alt_m}\t1")
    first = len(lines) - 1
    for i, (cmd, lat, lon, alt) in enumerate(rows, first):
        lines.append(f"{i}\t0\t3\t{cmd}\t0\t0\t0\t0\t{lat:.7f}\t{lon:.7f}\t{alt}\t1")
    return "\n".join(lines) + "\n"


def test_ardupilot_parameters_by_ftp_at_once_and_a_mission_flown(tmp_path: Path) -> None:
    (tmp_path / "mission.txt").write_text(wpl("ardupilot"))
    with mavproxy_and_vehicle("ardupilot", tmp_path) as mp:
        detected = mp.wait("Detected vehicle", 30)
        received = mp.wait("parameters (ftp)", 10)
        assert received - detected < 2.0, mp.transcript()
        mp.send("wp load mission.txt")
        mp.wait("Flight plan received", 10)
        mp.send("mode guided")
        mp.wait("Mode GUIDED", 10)
        mp.send("arm throttle")
        mp.wait("ARMED", 10)
        mp.send("takeoff 5")
        mp.wait("Takeoff complete", 20)
        mp.send("mode auto")
        for n in range(1, 5):
            mp.wait(f"Reached command #{n}", 40)
        mp.wait("Landing detected, disarmed", 30)


def test_px4_parameters_after_the_ftp_refusal_and_a_mission_flown(tmp_path: Path) -> None:
    """PX4 serves no @PARAM: MAVProxy's FTP attempt is refused at once and it lists the
    parameters instead (its own retry and 1 s idle check make that about 2.5 s)."""
    (tmp_path / "mission.txt").write_text(wpl("px4"))
    with mavproxy_and_vehicle("px4", tmp_path) as mp:
        detected = mp.wait("Detected vehicle", 30)
        received = mp.wait("Received", 10)
        assert "parameters" in mp.seen[-1][1] and received - detected < 4.0, mp.transcript()
        mp.send("wp load mission.txt")
        mp.wait("Sent all 4 waypoints", 10)
        # MAVProxy 1.8.75's ``mode MISSION`` fails against any PX4 (it hands pymavlink's px4_map
        # tuple to set_mode): the command it would send, by hand.
        mp.send("long DO_SET_MODE 1 4 4")
        mp.wait("Mode AUTO.MISSION", 10)
        mp.send("arm throttle")
        for n in range(1, 4):
            mp.wait(f"waypoint {n}", 40)
        mp.wait("Landing detected, disarmed", 40)
