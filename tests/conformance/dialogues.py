"""The conformance dialogues: the exchanges a ground station or a companion computer has with an
autopilot, each reduced to named observations (``field -> value``, JSON values).

One dialogue is one function of a ``Link`` and the firmware family (``px4`` or ``ardupilot``: the
mode numbers and the take-off rules differ). They run in the order of ``DIALOGUES`` on one
vehicle, from its boot: each leaves it on the ground, disarmed, in its hold mode. The same
functions make the firmware's transcript (``record.py``, with the firmware) and, in CI, the
persona's observations that ``rules.py`` compares with it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from tests.conformance.link import GCS_SYSTEM, Item, Link, download, upload

M = mavlink
Observations = dict[str, Any]
PX4, ARDUPILOT = "px4", "ardupilot"
PX4_MODES = {"AUTO.LOITER": (4, 3), "AUTO.TAKEOFF": (4, 2), "AUTO.MISSION": (4, 4), "AUTO.RTL": (4, 5),
             "AUTO.LAND": (4, 6), "OFFBOARD": (6, 0), "POSCTL": (3, 0), "ALTCTL": (2, 0)}  # fmt: skip
"""PX4's main and sub modes (``custom_mode`` bytes 2 and 3) of the modes the dialogue asks for."""
ARDUPILOT_MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9,
                   "BRAKE": 17}  # fmt: skip
HOLD = {PX4: "AUTO.LOITER", ARDUPILOT: "LOITER"}
UNKNOWN_COMMAND = 31999
"""A command id no firmware implements."""
CAPABILITIES = {
    name.removeprefix("MAV_PROTOCOL_CAPABILITY_"): value
    for name, value in vars(M).items()
    if name.startswith("MAV_PROTOCOL_CAPABILITY_") and name != "MAV_PROTOCOL_CAPABILITY_ENUM_END"
}


def _custom_mode(family: str, mode: str) -> int:
    if family == PX4:
        main, sub = PX4_MODES[mode]
        return (main << 16) | (sub << 24)
    return ARDUPILOT_MODES[mode]


def set_mode(link: Link, family: str, mode: str) -> int | None:
    """MAV_CMD_DO_SET_MODE to ``mode``; its ACK's result."""
    if family == PX4:
        main, sub = PX4_MODES[mode]
        return link.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
    return link.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPILOT_MODES[mode])


def _mode_after(link: Link, seconds: float = 1.5) -> int:
    link.pump(seconds)
    assert link.heartbeat is not None
    return int(link.heartbeat.custom_mode)


def heartbeat(link: Link, family: str) -> Observations:
    """The autopilot's HEARTBEAT, and how often it comes (from the times of 6 of them)."""
    arrivals: list[float] = []
    deadline = time.monotonic() + 10.0
    while len(arrivals) < 6 and time.monotonic() < deadline:
        if link.recv(("HEARTBEAT",), 2.0, lambda m: m.autopilot != M.MAV_AUTOPILOT_INVALID) is not None:
            arrivals.append(time.monotonic())
    hb = link.heartbeat
    assert hb is not None
    return {
        "type": hb.type,
        "autopilot": hb.autopilot,
        "mavlink_version": hb.mavlink_version,
        "custom_mode_enabled": bool(hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
        "armed": bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED),
        "system_status": hb.system_status,
        "boot_custom_mode": hb.custom_mode,
        "rate_hz": round((len(arrivals) - 1) / (arrivals[-1] - arrivals[0]), 2) if len(arrivals) > 1 else 0.0,
    }


def autopilot_version(link: Link, family: str) -> Observations:
    """AUTOPILOT_VERSION, asked for with MAV_CMD_REQUEST_MESSAGE."""
    mark = link.received
    result = link.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    msg = link.since("AUTOPILOT_VERSION", mark, 3.0)
    assert msg is not None, "no AUTOPILOT_VERSION"
    version = msg.flight_sw_version
    return {
        "request_result": result,
        "capabilities": sorted(name for name, bit in CAPABILITIES.items() if msg.capabilities & bit),
        "version": [version >> 24, (version >> 16) & 0xFF],
        "version_type": version & 0xFF,
    }


def parameters(link: Link, family: str) -> Observations:
    """The whole parameter list (PARAM_REQUEST_LIST, the missing indices read one by one): each
    parameter's MAVLink type and value at boot."""
    link.conn.mav.param_request_list_send(*link.target)
    got: dict[int, Any] = {}
    total = None
    deadline = time.monotonic() + 60.0
    bytewise = family == PX4
    while time.monotonic() < deadline and (total is None or len(got) < total):
        msg = link.recv(("PARAM_VALUE",), 2.0)
        if msg is None:
            for index in sorted(set(range(total or 0)) - got.keys())[:20]:
                link.conn.mav.param_request_read_send(*link.target, b"", index)
            continue
        total = msg.param_count
        got[msg.param_index] = (msg.param_id, msg.param_type, link.param_value(msg, bytewise))
    assert total is not None and len(got) == total, f"{len(got)} of {total} parameters"
    out: Observations = {"count": total}
    for name, kind, value in got.values():
        out[f"{name}"] = [kind, value]
    return out


def message_interval(link: Link, family: str) -> Observations:
    """MAV_CMD_SET_MESSAGE_INTERVAL for LOCAL_POSITION_NED at 10 Hz, the rate that comes, and
    MAV_CMD_GET_MESSAGE_INTERVAL's answer (once the position is known: after arming)."""
    wanted = M.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    result = link.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, wanted, 100_000)
    link.pump(1.0)
    start, count = time.monotonic(), 0
    while time.monotonic() - start < 4.0:
        if link.recv(("LOCAL_POSITION_NED",), 0.5) is not None:
            count += 1
    mark = link.received
    get_result = link.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, wanted)
    answer = link.since("MESSAGE_INTERVAL", mark, 2.0)
    return {
        "set_result": result,
        "rate_hz": count / 4.0,
        "get_result": get_result,
        "interval_us": None if answer is None else answer.interval_us,
    }


def bad_commands(link: Link, family: str) -> Observations:
    """What a COMMAND_ACK says of a command no firmware has, and of a message that does not exist."""
    return {
        "unknown_command": link.command(UNKNOWN_COMMAND),
        "request_unknown_message": link.command(M.MAV_CMD_REQUEST_MESSAGE, 59999),
    }


def modes(link: Link, family: str) -> Observations:
    """Each mode asked for on the ground, disarmed: the ACK's result and the custom_mode the
    HEARTBEAT says then (back to the hold mode after each)."""
    out: Observations = {}
    names = PX4_MODES if family == PX4 else ARDUPILOT_MODES
    for name in names:
        if name == HOLD[family]:
            continue
        out[f"{name}.result"] = set_mode(link, family, name)
        out[f"{name}.custom_mode"] = _mode_after(link)
        set_mode(link, family, HOLD[family])
        link.pump(0.5)
    out[f"{HOLD[family]}.result"] = set_mode(link, family, HOLD[family])
    out[f"{HOLD[family]}.custom_mode"] = _mode_after(link)
    return out


def arming(link: Link, family: str) -> Observations:
    """Arming once the autopilot is ready (accepted, in the take-off mode) and disarming; then
    arming in a mode that does not arm (LAND: refused, with what it says)."""
    out: Observations = {}
    armable = HOLD[PX4] if family == PX4 else "GUIDED"
    set_mode(link, family, armable)
    out["ready.result"], _ = _arm_when_ready(link)
    link.pump(1.0)
    out["ready.armed"] = _armed(link)
    out["disarm.result"] = link.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    link.pump(1.0)
    out["disarm.armed"] = _armed(link)
    land = "AUTO.LAND" if family == PX4 else "LAND"
    set_mode(link, family, land)
    link.pump(1.0)
    mark = len(link.texts)
    out["in_land.result"] = link.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    link.pump(1.0)
    out["in_land.texts"] = link.texts_since(mark)
    out["in_land.armed"] = _armed(link)
    if out["in_land.armed"]:
        link.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
    set_mode(link, family, HOLD[family])
    link.pump(0.5)
    return out


def _armed(link: Link) -> bool:
    assert link.heartbeat is not None
    return bool(link.heartbeat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)


def _arm_when_ready(link: Link, limit_s: float = 90.0) -> tuple[int | None, int]:
    """Arm, asking again every second until accepted (the pre-arm checks pass some seconds after
    boot); the accepted result and how many tries it took."""
    deadline = time.monotonic() + limit_s
    tries = 0
    while time.monotonic() < deadline:
        tries += 1
        result = link.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        if result == M.MAV_RESULT_ACCEPTED:
            return result, tries
        link.pump(1.0)
    return None, tries


def takeoff(link: Link, family: str) -> Observations:
    """Armed, MAV_CMD_NAV_TAKEOFF (PX4 from its hold mode with its own height; ArduCopter in
    GUIDED to 5 m), the height it stops at and the mode it holds in; then LAND, until it disarms."""
    out: Observations = {}
    if family == ARDUPILOT:
        set_mode(link, family, "GUIDED")
    out["arm_result"], _ = _arm_when_ready(link)
    height = math.nan if family == PX4 else 5.0
    out["result"] = link.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, height)
    modes_seen: list[int] = []
    top = _climb(link, modes_seen)
    out["height_m"] = round(top, 2)
    out["modes"] = _distinct(modes_seen)
    out["land_result"] = link.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    landed = link.recv(("HEARTBEAT",), 90.0, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    out["disarmed_after_land"] = landed is not None
    if family == ARDUPILOT:
        set_mode(link, family, HOLD[family])
    link.pump(1.0)
    return out


def _climb(link: Link, modes_seen: list[int], limit_s: float = 40.0) -> float:
    """The height above home (m) once the climb has stopped for 3 s, the modes seen on the way."""
    deadline = time.monotonic() + limit_s
    top, still_since = 0.0, None
    while time.monotonic() < deadline:
        msg = link.recv(("GLOBAL_POSITION_INT", "HEARTBEAT"), 1.0)
        if msg is None:
            continue
        if msg.get_type() == "HEARTBEAT":
            modes_seen.append(int(msg.custom_mode))
            continue
        height, climbing = msg.relative_alt / 1000.0, abs(msg.vz) > 10
        top = max(top, height)
        if height > 1.0 and not climbing:
            still_since = still_since or time.monotonic()
            if time.monotonic() - still_since > 3.0:
                return height
        else:
            still_since = None
    return top


def _distinct(values: list[int]) -> list[int]:
    out: list[int] = []
    for v in values:
        if not out or out[-1] != v:
            out.append(v)
    return out


MISSION_ALT_M = 5.0
LEGS = ((0.0, 10.0), (10.0, 10.0))
"""The mission's waypoints, metres north and east of home."""
FAR_M = 50_000.0
"""The far mission's waypoint, metres north of home: beyond any firmware's first-waypoint limit."""


def _waypoints(link: Link, legs: tuple[tuple[float, float], ...], family: str, takeoff: bool = True) -> list[Item]:
    """A take-off (``takeoff``) and waypoints at ``legs`` around home (the autopilot's
    HOME_POSITION); for ArduPilot item 0 is home itself, as MAVProxy and Mission Planner send it."""
    home = link.home()
    items = [Item(M.MAV_CMD_NAV_TAKEOFF, round(home.lat_deg * 1e7), round(home.lon_deg * 1e7), MISSION_ALT_M)]
    items = items if takeoff else []
    for north, east in legs:
        lat, lon, _ = home.to_global(north, east, 0.0)
        items.append(Item(M.MAV_CMD_NAV_WAYPOINT, round(lat * 1e7), round(lon * 1e7), MISSION_ALT_M))
    if family == ARDUPILOT:
        items.insert(0, Item(M.MAV_CMD_NAV_WAYPOINT, round(home.lat_deg * 1e7), round(home.lon_deg * 1e7), 0.0,
                             frame=M.MAV_FRAME_GLOBAL_INT))  # fmt: skip
    return items


def mission(link: Link, family: str) -> Observations:
    """A mission uploaded, downloaded and flown (MISSION_START once armed), the items it says it
    reached, then a landing; and a mission whose first waypoint is 50 km away: what the upload's
    ACK and the autopilot say, and whether it takes the mission mode."""
    out: Observations = {}
    items = _waypoints(link, LEGS, family)
    out["upload"] = upload(link, items)
    got = download(link)
    out["download_count"] = None if got is None else len(got)
    out["download_equal"] = (
        got is not None
        and [(i.command, i.lat_e7, i.lon_e7) for i in got][-3:] == [(i.command, i.lat_e7, i.lon_e7) for i in items][-3:]
    )
    if family == ARDUPILOT:
        set_mode(link, family, "GUIDED")
    out["arm_result"], _ = _arm_when_ready(link)
    out["start_result"] = link.command(M.MAV_CMD_MISSION_START, 0, 0)
    reached: list[int] = []
    last = len(items) - 1
    deadline = time.monotonic() + 90.0
    while time.monotonic() < deadline and (not reached or reached[-1] < last):
        msg = link.recv(("MISSION_ITEM_REACHED",), 1.0)
        if msg is not None and (not reached or msg.seq != reached[-1]):
            reached.append(int(msg.seq))
    out["reached"] = reached
    link.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    out["disarmed_after_land"] = (
        link.recv(("HEARTBEAT",), 90.0, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) is not None
    )
    set_mode(link, family, HOLD[family])
    link.pump(1.0)
    mark_texts = len(link.texts)
    out["far.upload"] = upload(link, _waypoints(link, ((FAR_M, 0.0),), family, takeoff=False))
    link.pump(2.0)  # PX4 checks a mission after its ACK
    out["far.texts"] = link.texts_since(mark_texts)
    mission_mode = "AUTO.MISSION" if family == PX4 else "AUTO"
    out["far.mode_result"] = set_mode(link, family, mission_mode)
    out["far.custom_mode"] = _mode_after(link)
    mark_texts = len(link.texts)
    out["far.start_result"] = link.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)  # in the mission mode: its start
    link.pump(2.0)
    out["far.start_texts"] = link.texts_since(mark_texts)
    out["far.started"] = _armed(link)
    if out["far.started"]:
        link.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
    set_mode(link, family, HOLD[family])
    link.pump(0.5)
    return out


VELOCITY_ONLY = 0b0000_1101_1100_0111
"""SET_POSITION_TARGET_LOCAL_NED's type mask of a velocity setpoint (yaw rate ignored too)."""
SETPOINT_MPS = 1.0
GUIDED = {PX4: "OFFBOARD", ARDUPILOT: "GUIDED"}
"""The mode that flies a companion's setpoints."""


def _hover(link: Link, family: str) -> None:
    """Armed once ready and taken off (PX4 from its hold mode to its own height, ArduCopter in
    GUIDED to 5 m), until the climb has stopped."""
    set_mode(link, family, HOLD[PX4] if family == PX4 else "GUIDED")
    _arm_when_ready(link)
    link.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan if family == PX4 else 5.0)
    _climb(link, [])


def _stream(link: Link, seconds: float, north_mps: float, until: Callable[[], bool] = lambda: False) -> None:
    """Velocity setpoints north at 10 Hz for ``seconds`` or until ``until()``, reading what comes
    between them."""
    end = time.monotonic() + seconds
    while time.monotonic() < end and not until():
        link.conn.mav.set_position_target_local_ned_send(
            0, *link.target, M.MAV_FRAME_LOCAL_NED, VELOCITY_ONLY, 0, 0, 0, north_mps, 0, 0, 0, 0, 0, 0, 0
        )
        link.pump(0.1)


def _speed(link: Link) -> float:
    msg = link.recv(("LOCAL_POSITION_NED",), 2.0)
    return math.nan if msg is None else round(math.hypot(msg.vx, msg.vy), 2)


def _distance(link: Link) -> float:
    """The horizontal distance (m) of the last LOCAL_POSITION_NED from the home the last
    HOME_POSITION gives (both firmwares set home where they arm); 0 before one."""
    seen, home = link.latest.get("LOCAL_POSITION_NED"), link.latest.get("HOME_POSITION")
    if seen is None:
        return 0.0
    north, east = (0.0, 0.0) if home is None else (home[1].x, home[1].y)
    return math.hypot(seen[1].x - north, seen[1].y - east)


def _until_disarmed(link: Link, limit_s: float = 120.0) -> tuple[bool, float]:
    """Whether it disarmed within ``limit_s``, and the highest it was above home (m) meanwhile."""
    deadline, top = time.monotonic() + limit_s, 0.0
    while time.monotonic() < deadline:
        msg = link.recv(("GLOBAL_POSITION_INT", "HEARTBEAT"), 1.0)
        if msg is not None and msg.get_type() == "GLOBAL_POSITION_INT":
            top = max(top, msg.relative_alt / 1000.0)
        elif msg is not None and not msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED:
            return True, top
    return False, top


AFTER_LOSS_S = {PX4: 2.5, ARDUPILOT: 5.0}
"""How long after the last setpoint the dialogue looks: a second after each firmware's loss
acts (PX4 COM_OF_LOSS_T 1 s; ArduCopter GUID_TIMEOUT 3 s, and its stop), and before PX4's
descent without a pilot reaches the ground."""


def _descent(link: Link) -> float:
    """The vertical speed (m/s, down) of the next LOCAL_POSITION_NED."""
    msg = link.recv(("LOCAL_POSITION_NED",), 2.0)
    return math.nan if msg is None else round(msg.vz, 1)


def setpoints(link: Link, family: str) -> Observations:
    """Offboard (PX4) or guided (ArduCopter) velocity setpoints: from a hover, 1 m/s north
    streamed, the mode switched, 4 s flown; the stream stopped, what the autopilot does after it
    (AFTER_LOSS_S: its offboard-loss failsafe); then MAV_CMD_NAV_RETURN_TO_LAUNCH until it has
    landed and disarmed: the modes on the way, how high it returned, where it landed."""
    out: Observations = {}
    _hover(link, family)
    _stream(link, 1.0, SETPOINT_MPS)
    out["mode_result"] = set_mode(link, family, GUIDED[family])
    _stream(link, 4.0, SETPOINT_MPS)
    assert link.heartbeat is not None
    out["custom_mode"] = int(link.heartbeat.custom_mode)
    out["speed_mps"] = _speed(link)
    link.pump(AFTER_LOSS_S[family] - 0.5)
    out["after_loss.custom_mode"] = _mode_after(link, 0.5)
    out["after_loss.speed_mps"] = _speed(link)
    out["after_loss.descent_mps"] = _descent(link)
    out["rtl.result"] = link.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    out["rtl.custom_mode"] = _mode_after(link, 1.0)
    out["rtl.disarmed"], top = _until_disarmed(link)
    out["rtl.return_height_m"] = round(top, 1)
    out["rtl.home_distance_m"] = round(_distance(link), 1)
    set_mode(link, family, HOLD[family])
    link.pump(0.5)
    return out


FENCE_RADIUS_M = 30.0
"""The circle fence about home: ArduCopter's smallest FENCE_RADIUS."""
FENCE_ON = {
    PX4: (("GF_MAX_HOR_DIST", FENCE_RADIUS_M),),
    ARDUPILOT: (("FENCE_RADIUS", FENCE_RADIUS_M), ("FENCE_ENABLE", 1)),
}
FENCE_OFF = {PX4: (("GF_MAX_HOR_DIST", 0.0),), ARDUPILOT: (("FENCE_ENABLE", 0), ("FENCE_RADIUS", 150.0))}
"""The fence's parameters set, and back to the firmware's defaults (each firmware's own fence action)."""
FENCE_OUT_MPS = 3.0


def _set_params(link: Link, family: str, params: tuple[tuple[str, float], ...]) -> dict[str, Any]:
    return {f"set.{name}": link.set_param(name, value, family == PX4) for name, value in params}


def fence(link: Link, family: str) -> Observations:
    """A circle fence of FENCE_RADIUS_M about home (PX4 GF_MAX_HOR_DIST; ArduCopter FENCE_RADIUS and
    FENCE_ENABLE), with each firmware's default action: from a hover, setpoints 3 m/s north until the
    autopilot leaves offboard/guided (or 25 s); the mode it takes, what it says, how far out it got;
    then a return until it has landed and disarmed, and the fence off again."""
    out = _set_params(link, family, FENCE_ON[family])
    _hover(link, family)
    _stream(link, 1.0, FENCE_OUT_MPS)
    out["mode_result"] = set_mode(link, family, GUIDED[family])
    guided = _custom_mode(family, GUIDED[family])
    _stream(link, 3.0, FENCE_OUT_MPS, lambda: link.heartbeat is not None and link.heartbeat.custom_mode == guided)
    mark, farthest = len(link.texts), 0.0

    def left_guided() -> bool:
        nonlocal farthest
        farthest = max(farthest, _distance(link))
        return link.heartbeat is not None and link.heartbeat.custom_mode != guided

    _stream(link, 25.0, FENCE_OUT_MPS, left_guided)
    out["breached"] = left_guided()
    out["breach.custom_mode"] = _mode_after(link, 2.0)
    out["breach.farthest_m"] = round(max(farthest, _distance(link)), 1)
    out["breach.texts"] = link.texts_since(mark)
    status = link.latest.get("FENCE_STATUS")
    out["fence_status"] = None if status is None else [status[1].breach_status, status[1].breach_type]
    out["rtl.result"] = link.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    out["rtl.disarmed"], _ = _until_disarmed(link)
    out.update({f"off.{k}": v for k, v in _set_params(link, family, FENCE_OFF[family]).items()})
    set_mode(link, family, HOLD[family])
    link.pump(0.5)
    return out


GCS_LOSS_ON = {PX4: (("NAV_DLL_ACT", 2),), ARDUPILOT: (("MAV_GCS_SYSID", GCS_SYSTEM), ("FS_GCS_ENABLE", 1))}
GCS_LOSS_OFF = {PX4: (("NAV_DLL_ACT", 0),), ARDUPILOT: (("FS_GCS_ENABLE", 0), ("MAV_GCS_SYSID", 255))}
"""The link-loss failsafe on (a return: PX4 NAV_DLL_ACT 2, ArduCopter FS_GCS_ENABLE 1 for the
ground station MAV_GCS_SYSID names), and back to the firmware's defaults."""


def link_loss(link: Link, family: str) -> Observations:
    """The ground station's link lost: with the link-loss failsafe on, the dialogue's heartbeats
    every second through a take-off and 3 s of hover, then none: the seconds until the autopilot
    acts, the mode it takes and what it says; the heartbeats again: what it says; then until it has
    landed and disarmed."""
    link.beating = True
    out = _set_params(link, family, GCS_LOSS_ON[family])
    _hover(link, family)
    link.pump(3.0)
    assert link.heartbeat is not None
    hovering = link.heartbeat.custom_mode
    link.beating, mark, silent = False, len(link.texts), time.monotonic()
    acted = link.recv(("HEARTBEAT",), 30.0, lambda m: m.custom_mode != hovering)
    out["lost.after_s"] = None if acted is None else round(time.monotonic() - silent, 1)
    out["lost.custom_mode"] = _mode_after(link, 1.0)
    out["lost.texts"] = link.texts_since(mark)
    link.beating, mark = True, len(link.texts)
    link.pump(3.0)
    out["regained.texts"] = link.texts_since(mark)
    out["disarmed"], _ = _until_disarmed(link)
    out.update({f"off.{k}": v for k, v in _set_params(link, family, GCS_LOSS_OFF[family]).items()})
    link.beating = False
    set_mode(link, family, HOLD[family])
    link.pump(0.5)
    return out


TELEMETRY = ("HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE",
             "ATTITUDE_QUATERNION", "GPS_RAW_INT", "HOME_POSITION", "BATTERY_STATUS", "VFR_HUD", "SYSTEM_TIME",
             "ALTITUDE", "POSITION_TARGET_LOCAL_NED", "MISSION_CURRENT", "FENCE_STATUS")  # fmt: skip
"""The streamed messages whose rates the dialogue reports one by one; the others by name."""
TELEMETRY_S = 10.0


def telemetry(link: Link, family: str) -> Observations:
    """What streams without a request (PX4's onboard link; ArduCopter's SERIAL0 after the streams
    MAVProxy asks for at 4 Hz), on the ground, disarmed: each of TELEMETRY's rates over 10 s, and
    which other messages came."""
    before = dict(link.counts)
    link.pump(TELEMETRY_S)
    came = {kind: n - before.get(kind, 0) for kind, n in link.counts.items() if n > before.get(kind, 0)}
    out: Observations = {f"{kind}_hz": round(came.get(kind, 0) / TELEMETRY_S, 1) for kind in TELEMETRY}
    out["others"] = sorted(set(came) - set(TELEMETRY) - {"STATUSTEXT", "PARAM_VALUE", "COMMAND_ACK"})
    return out


DIALOGUES: dict[str, Callable[[Link, str], Observations]] = {
    "heartbeat": heartbeat,
    "telemetry": telemetry,
    "autopilot_version": autopilot_version,
    "parameters": parameters,
    "bad_commands": bad_commands,
    "modes": modes,
    "arming": arming,
    "message_interval": message_interval,
    "takeoff": takeoff,
    "mission": mission,
    "setpoints": setpoints,
    "fence": fence,
    "link_loss": link_loss,
}
"""Every dialogue, in the order one vehicle goes through them."""


def converse(url: str, family: str, only: tuple[str, ...] = ()) -> dict[str, Observations]:
    """The dialogues (``only`` these, when given) with the autopilot at ``url``."""
    link = Link(url)
    try:
        link.wait_heartbeat()
        if family == ARDUPILOT:  # as MAVProxy and Mission Planner ask for ArduPilot's streams (its SRn_*)
            link.conn.mav.request_data_stream_send(*link.target, M.MAV_DATA_STREAM_ALL, 4, 1)
        return {name: run(link, family) for name, run in DIALOGUES.items() if not only or name in only}
    finally:
        link.close()
