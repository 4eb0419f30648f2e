"""Bad MAVLink input never crashes, silences or corrupts a vehicle: the cases fuzzing found, each a
regression test, then a property-based fuzz of the whole intake (both personas)."""

from __future__ import annotations

import math
import subprocess
from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.sim import M, SimVehicle
from vehicles.mavlink.link import pack

if TYPE_CHECKING:
    from harness.ground.gcs import GroundStation


class PackingSim(SimVehicle):
    """A simulated vehicle whose every sent message is clamped and packed as the real link does."""

    def __init__(self, persona: str) -> None:
        super().__init__(persona)
        self._mav = M.MAVLink(None, srcSystem=1, srcComponent=1)

        def send(msg: M.MAVLink_message) -> None:
            pack(msg, self._mav)  # as the link does: raises if a field cannot be made to fit
            self.sent.append(msg)

        self.vehicle.link.send = send  # type: ignore[method-assign]

    def airborne(self) -> None:
        """Armed and in the air: PX4 takes off as it is; ArduPilot in GUIDED, as it requires."""
        if self.ap.persona.name == "ardupilot":
            self.run(1.5)
            assert self.set_mode(4) == M.MAV_RESULT_ACCEPTED
            assert self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
            assert self.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == M.MAV_RESULT_ACCEPTED
            self.run_until(lambda: self.ap.landed_state == M.MAV_LANDED_STATE_IN_AIR, 20)
        else:
            self.take_off()

    def healthy(self) -> None:
        """State finite and within the model's limits, and the heartbeat still on its schedule."""
        m = self.vehicle.model
        for value in (m.position_ned, m.velocity_ned, m.attitude, m.body_rates):
            assert np.all(np.isfinite(value))
        lim = m.params.limits
        assert float(np.hypot(*m.velocity_ned[:2])) <= lim.max_speed * 1.5 + 1.0
        assert np.all(np.abs(m.attitude[:2]) <= lim.max_tilt * 1.5)
        self.sent.clear()
        self.run(1.5)
        assert any(msg.get_type() == "HEARTBEAT" for msg in self.sent), "no heartbeat for 1.5 s"


@pytest.fixture(params=["px4", "ardupilot"])
def sim(request: pytest.FixtureRequest) -> Iterator[PackingSim]:
    s = PackingSim(request.param)
    yield s
    s.close()


def test_a_huge_message_interval_is_refused_and_get_interval_still_packs(sim: PackingSim) -> None:
    """Case 1: 3e9 us was ACCEPTED, then GET_MESSAGE_INTERVAL crashed the process."""
    assert sim.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 3e9) == M.MAV_RESULT_DENIED
    assert sim.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE) == M.MAV_RESULT_ACCEPTED
    assert sim.last("MESSAGE_INTERVAL").interval_us > 0
    sim.healthy()


def test_a_handlers_bug_is_a_failed_command_not_an_exit(sim: PackingSim, monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(*_: object) -> None:
        raise RuntimeError("a bug")

    monkeypatch.setattr(sim.vehicle.commands, "run", broken)
    assert sim.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED
    assert sim.vehicle.handler_errors == {"COMMAND_LONG": 1}
    assert "internal error handling COMMAND_LONG" in sim.texts()
    sim.healthy()


def test_a_huge_yaw_or_yaw_rate_setpoint_is_refused(sim: PackingSim) -> None:
    """Case 3: yaw 1e30 spun the vehicle at 2.25 rad/s; yaw_rate 1e30 was accepted."""
    sim.airborne()
    for field in ("yaw", "yaw_rate"):
        sim.sent.clear()
        mask = 0b100111000111 if field == "yaw" else 0b010111000111
        yaw, yaw_rate = (1e30, 0.0) if field == "yaw" else (0.0, 1e30)
        sim.velocity(0.0, 0.0, 0.0, mask=mask, yaw=yaw, yaw_rate=yaw_rate)

        assert any("outside" in t for t in sim.texts()), sim.texts()
    sim.run(2.0)
    assert abs(sim.vehicle.model.body_rates[2]) < 0.1
    sim.healthy()


def test_the_heartbeat_cannot_be_stopped_or_slowed_below_1_hz(sim: PackingSim) -> None:
    """Case 5: SET_MESSAGE_INTERVAL(HEARTBEAT, -1) silenced it and a GCS lost the vehicle."""
    for interval in (-1, 5e6):
        assert sim.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT, interval) == M.MAV_RESULT_DENIED
    assert sim.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT, 5e5) == M.MAV_RESULT_ACCEPTED
    sim.healthy()


def test_a_reposition_far_above_the_limits_is_denied(sim: PackingSim) -> None:
    """Case 6: DO_REPOSITION to 3.4e38 m was ACCEPTED and the vehicle climbed for ever."""
    sim.airborne()
    assert sim.command(M.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, math.nan, math.nan, 3.4e38) == M.MAV_RESULT_DENIED
    sim.healthy()


def test_a_flood_of_parameter_requests_costs_one_paced_list(sim: PackingSim) -> None:
    """Case 4: one 64 KB datagram of 4,679 PARAM_REQUEST_LIST stalled the vehicle for 5.7 s and
    drew 5.4 MB of PARAM_VALUE. Now a datagram gives at most MAX_FRAMES frames, and requests
    restart one paced stream, as PX4's do."""
    from vehicles.autopilot.param_server import PARAMS_PER_BURST
    from vehicles.mavlink.link import MAX_FRAMES, MavlinkLink

    frame = sim.client.param_request_list_encode(1, 1).pack(sim.client)
    flood = frame * (65000 // len(frame))
    with MavlinkLink(1, 1, ("127.0.0.1", 0), ("127.0.0.1", 9)) as link:
        assert len(link._parse(flood)) == MAX_FRAMES and link.stats.dropped_frames == 1
    sim.sent.clear()
    for _ in range(MAX_FRAMES):
        sim.deliver(sim.client.param_request_list_encode(1, 1))
    sim.run(0.0)
    assert sum(m.get_type() == "PARAM_VALUE" for m in sim.sent) <= PARAMS_PER_BURST
    sim.run(2.0)
    values = [m for m in sim.sent if m.get_type() == "PARAM_VALUE"]
    count = values[0].param_count
    assert sorted({v.param_index for v in values}) == list(range(count)) and len(values) <= count + PARAMS_PER_BURST
    sim.healthy()


_FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.sampled_from([0.0, -1.0, 1.0, 1e30, -1e30, 3e9, math.nan, math.inf]),
)
_IDS = st.integers(0, 255)
PARAM_NAMES = [
    b"SIM_PAYLOAD_KG",
    b"MPC_XY_VEL_MAX",
    b"MIS_TAKEOFF_ALT",
    b"GF_ACTION",
    b"GF_MAX_HOR_DIST",
    b"NAV_ACC_RAD",
    b"WPNAV_SPEED",
    b"ANGLE_MAX",
    b"FENCE_ENABLE",
    b"FENCE_RADIUS",
    b"AUTO_OPTIONS",
    b"ARMING_CHECK",
    b"RTL_ALT",
    b"NAV_DLL_ACT",
    b"FS_GCS_ENABLE",
    b"FS_GCS_TIMEOUT",
    b"NOPE",
    b"\xff",
]
MISSION_COMMANDS = [16, 17, 19, 20, 21, 22, 177, 178, 5001, 5002, 5003, 5004, 5100, 183, 0, 65535]


def _message(draw: st.DrawFn, client: M.MAVLink) -> M.MAVLink_message:
    kind = draw(
        st.sampled_from(
            [
                "command_long",
                "command_int",
                "setpoint",
                "set_mode",
                "param_set",
                "param_read",
                "param_list",
                "mission_count",
                "mission_item",
                "mission_request",
                "mission_other",
                "ftp",
                "timesync",
                "ping",
            ]
        )
    )
    f = [draw(_FLOATS) for _ in range(16)]
    if kind == "command_long":
        cmd = draw(
            st.sampled_from([16, 20, 21, 22, 176, 185, 192, 207, 211, 224, 300, 400, 410, 511, 512, 519, 520, 0, 65535])
        )
        return client.command_long_encode(1, 1, cmd, 0, *f[:7])
    if kind == "command_int":
        cmd = draw(st.sampled_from([192, 176, 400, 511, 0]))
        return client.command_int_encode(
            1,
            1,
            draw(st.integers(0, 20)),
            cmd,
            0,
            0,
            *f[:4],
            draw(st.integers(-(2**31), 2**31 - 1)),
            draw(st.integers(-(2**31), 2**31 - 1)),
            f[4],
        )
    if kind == "setpoint":
        return client.set_position_target_local_ned_encode(
            0, 1, 1, draw(st.integers(0, 21)), draw(st.integers(0, 65535)), *f[:11]
        )
    if kind == "set_mode":
        return client.set_mode_encode(1, draw(_IDS), draw(st.integers(0, 2**32 - 1)))
    if kind == "param_set":
        name = draw(st.sampled_from(PARAM_NAMES))
        return client.param_set_encode(1, 1, name, f[0], draw(st.sampled_from([9, 6, 4, 2, 1, 0, 255])))
    if kind == "param_read":
        return client.param_request_read_encode(1, 1, b"MPC_XY_P", draw(st.integers(-32768, 32767)))
    if kind == "param_list":
        return client.param_request_list_encode(1, 1)
    if kind == "mission_count":
        count = draw(st.one_of(st.integers(0, 6), st.integers(0, 65535)))
        return client.mission_count_encode(1, 1, count, draw(st.sampled_from([0, 1, 2, 255, 7])))
    if kind == "mission_item":
        return client.mission_item_int_encode(
            1,
            1,
            draw(st.integers(0, 8)),
            draw(st.sampled_from([0, 2, 3, 5, 6, 1, 255])),
            draw(st.sampled_from(MISSION_COMMANDS)),
            draw(st.integers(0, 255)),
            draw(st.integers(0, 255)),
            *f[:4],
            draw(st.one_of(st.integers(473977000, 473980000), st.integers(-(2**31), 2**31 - 1))),
            draw(st.one_of(st.integers(85455000, 85458000), st.integers(-(2**31), 2**31 - 1))),
            f[4],
            draw(st.sampled_from([0, 1, 2, 255])),
        )
    if kind == "mission_request":
        return client.mission_request_int_encode(1, 1, draw(st.integers(0, 65535)), draw(st.sampled_from([0, 1, 2, 9])))
    if kind == "mission_other":
        return draw(
            st.sampled_from(
                [
                    client.mission_request_list_encode(1, 1, draw(_IDS)),
                    client.mission_clear_all_encode(1, 1, draw(_IDS)),
                    client.mission_set_current_encode(1, 1, draw(st.integers(0, 65535))),
                    client.set_mode_encode(1, 1, draw(st.sampled_from([3, 4 << 16 | 4 << 24]))),
                    client.heartbeat_encode(draw(st.sampled_from([6, 18, 2])), 8, 0, 0, 4),
                ]
            )
        )
    if kind == "ftp":
        head = bytes([draw(_IDS), 0, draw(_IDS), draw(st.sampled_from([1, 2, 3, 4, 5, 14, 15, 7, 0, 255]))])
        body = head + bytes([draw(_IDS)]) + draw(st.binary(min_size=0, max_size=246))
        if draw(st.booleans()):
            body = body[:12] + b"@PARAM/param.pck" + body[28:]
        return client.file_transfer_protocol_encode(0, 1, 1, body.ljust(251, b"\0")[:251])
    if kind == "timesync":
        return client.timesync_encode(draw(st.integers(-(2**63), 2**63 - 1)), draw(st.integers(-(2**63), 2**63 - 1)))
    return client.ping_encode(draw(st.integers(0, 2**64 - 1)), draw(st.integers(0, 2**32 - 1)), 0, 0)


@st.composite
def _messages(draw: st.DrawFn) -> list[bytes]:
    client = M.MAVLink(None, srcSystem=255, srcComponent=190)
    out = []
    for _ in range(draw(st.integers(1, 12))):
        frame = bytearray(_message(draw, client).pack(client))
        if draw(st.booleans()) and len(frame) > 12:  # byte-level corruption of some frames
            i = draw(st.integers(0, len(frame) - 1))
            frame[i] = draw(st.integers(0, 255))
        out.append(bytes(frame))
    return out


@pytest.mark.parametrize("persona", ["px4", "ardupilot"])
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frames=_messages())
def test_any_intake_leaves_the_vehicle_alive_answering_and_sane(persona: str, frames: list[bytes]) -> None:
    """CI's fuzz of the intake: 150 examples a persona (about 30 s in all)."""
    _fuzz_intake(persona, frames)


@pytest.mark.long
@pytest.mark.parametrize("persona", ["px4", "ardupilot"])
@settings(max_examples=3000, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=False)
@given(frames=_messages())
def test_a_long_fuzz_of_the_intake(persona: str, frames: list[bytes]) -> None:
    """``pytest -m long``: 3,000 examples a persona (about 10 minutes in all), random each run."""
    _fuzz_intake(persona, frames)


def _fuzz_intake(persona: str, frames: list[bytes]) -> None:
    """0 crashes, 0 handler errors, 0 NaN states: alive, answering and sane after any intake."""
    sim = PackingSim(persona)
    try:
        sim.airborne()
        parser = M.MAVLink(None)
        parser.robust_parsing = True
        for frame in frames:
            for msg in parser.parse_buffer(frame) or []:
                if msg.get_type() != "BAD_DATA":
                    sim.vehicle.handle(msg)
            sim.vehicle.replan(sim.clock.t)
            sim.run(0.05)
        sim.healthy()
        assert sim.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
        assert not sim.vehicle.handler_errors, sim.vehicle.handler_errors
    finally:
        sim.close()


def _cases(gcs: GroundStation) -> list[bytes]:
    """The six cases fuzzing found, as the datagrams that did it (case 4 as one 64 KB datagram)."""
    mav = gcs.mav
    attitude, heartbeat = M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_HEARTBEAT
    cmd = mav.command_long_encode
    request = mav.param_request_list_encode(1, 1).pack(mav)
    return [
        cmd(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, attitude, 3e9, 0, 0, 0, 0, 0).pack(mav),
        cmd(1, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, attitude, 0, 0, 0, 0, 0, 0).pack(mav),
        mav.param_set_encode(1, 1, b"SIM_TILT_D", 0.0, 9).pack(mav),
        mav.param_set_encode(1, 1, b"SIM_TILT_P", 3.0, 9).pack(mav),
        mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0b100111000111, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1e30, 0).pack(
            mav
        ),
        request * (65000 // len(request)),
        cmd(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, heartbeat, -1, 0, 0, 0, 0, 0).pack(mav),
        cmd(1, 1, M.MAV_CMD_DO_REPOSITION, 0, -1, 0, 0, math.nan, math.nan, math.nan, 3.4e38).pack(mav),
    ]


def _answers(gcs: GroundStation, proc: subprocess.Popen[bytes]) -> None:
    """Alive, heartbeating and answering a command, over its real socket."""
    assert proc.poll() is None, "the vehicle process died"
    gcs.wait("HEARTBEAT", timeout=3.0)
    gcs.sync()  # the sprayed commands' late ACKs (one may be for REQUEST_MESSAGE) are behind us
    assert (
        gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout=5.0, attempts=5)
        == M.MAV_RESULT_ACCEPTED
    )
    position = gcs.wait("LOCAL_POSITION_NED", timeout=3.0)
    assert all(
        math.isfinite(v) and abs(v) < 1e4
        for v in (position.x, position.y, position.z, position.vx, position.vy, position.vz)
    )


@pytest.mark.parametrize("persona", ["px4", "ardupilot"])
def test_the_vehicle_process_survives_the_fuzzing_cases_and_random_datagrams(persona: str) -> None:
    """The process itself, over UDP: the six cases, then a hypothesis-driven stream of random and
    corrupted datagrams; after each batch it still lives, heartbeats, answers and stays sane."""
    from harness.ground.gcs import vehicle_process

    with vehicle_process("--persona", persona) as (proc, gcs):
        for data in _cases(gcs):
            gcs.send_raw(data)
        _answers(gcs, proc)

        @settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
        @given(frames=_messages())
        def spray(frames: list[bytes]) -> None:

            gcs.send_raw(b"".join(frames))
            assert proc.poll() is None

        spray()
        # the last thing sprayed may be a refused REQUEST_MESSAGE whose ACK is still on its way
        gcs.send(gcs.mav.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 65535, 0, 0, 0, 0, 0, 0))
        _answers(gcs, proc)


def test_a_field_outside_its_type_is_clamped_only_when_it_would_not_pack() -> None:
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    fine = mav.attitude_encode(10, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    assert pack(fine, mav)[1] == 0
    wrong = mav.global_position_int_encode(1, 2**40, -(2**40), 3, 4, 10**6, -(10**6), math.nan, 99999)
    frame, clamped = pack(wrong, mav)
    parsed = M.MAVLink(None).parse_buffer(frame)[0]
    assert clamped == 6 and (parsed.lat, parsed.lon, parsed.vx, parsed.vy, parsed.vz, parsed.hdg) == (
        2**31 - 1,
        -(2**31),
        32767,
        -32768,
        0,
        65535,
    )
