"""Each persona's parameters: its firmware's names, units, types and encodings; parameter files in
each ground station's format, loaded and read back; the version facts a ground station reads."""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from contracts.errors import ConfigError
from tests.sim import SimVehicle
from vehicles.autopilot.param_files import dump, load, parse
from vehicles.autopilot.param_tables import ARDUPILOT_SPECS, PX4_SPECS
from vehicles.config import VehicleOptions, VehicleProcessConfig

M = mavlink


def listing(sim: SimVehicle) -> dict[str, mavlink.MAVLink_message]:
    sim.sent.clear()
    sim.deliver(sim.client.param_request_list_encode(1, 1))
    sim.run(1.0)
    values = [m for m in sim.sent if m.get_type() == "PARAM_VALUE"]
    assert sorted(m.param_index for m in values) == list(range(values[0].param_count))
    return {m.param_id: m for m in values}


def as_int(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


def assert_reads_back(got: dict[str, mavlink.MAVLink_message], values: tuple, persona: str) -> None:
    """Each (name, value) is what the listing says, PX4's INT32 decoded from its bits."""
    for name, value in values:
        m = got[name]
        bytewise = persona == "px4" and m.param_type == M.MAV_PARAM_TYPE_INT32
        assert (as_int(m.param_value) if bytewise else m.param_value) == pytest.approx(value), name


@pytest.fixture(params=["px4", "ardupilot"])
def sim(request: pytest.FixtureRequest) -> Iterator[SimVehicle]:
    s = SimVehicle(request.param)
    yield s
    s.close()


def test_each_persona_serves_its_firmware_names_only() -> None:
    px4, ardupilot = listing(SimVehicle("px4")), listing(SimVehicle("ardupilot"))
    assert {"MPC_XY_VEL_MAX", "MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "GF_ACTION", "NAV_ACC_RAD"} <= set(px4)
    assert not any(n.startswith(("WPNAV_", "FENCE_", "SYSID_")) for n in px4)
    assert {"WPNAV_SPEED", "ANGLE_MAX", "RTL_ALT", "GUID_TIMEOUT", "FENCE_ENABLE", "BATT_CAPACITY"} <= set(ardupilot)
    assert {"MAV_SYSID", "ARMING_CHECK", "DISARM_DELAY", "LAND_SPEED", "WPNAV_RADIUS"} <= set(ardupilot)
    assert not any(n.startswith(("MPC_", "MIS_", "COM_", "GF_")) for n in ardupilot)
    assert list(px4) == sorted(px4)  # PX4 lists by name


def test_ardupilot_values_are_in_its_units_and_types() -> None:
    """ArduCopter's defaults as its SITL reports them, in cm, cm/s and centidegrees, but for the
    model's own limits (35 deg tilt, 12 m/s, 3 m/s up), which an airframe's values set."""
    p = listing(SimVehicle("ardupilot"))
    expect = {
        "WPNAV_SPEED": (1200.0, M.MAV_PARAM_TYPE_REAL32),
        "WPNAV_SPEED_UP": (300.0, M.MAV_PARAM_TYPE_REAL32),
        "WPNAV_ACCEL": (250.0, M.MAV_PARAM_TYPE_REAL32),
        "WPNAV_RADIUS": (200.0, M.MAV_PARAM_TYPE_REAL32),
        "WPNAV_SPEED_DN": (150.0, M.MAV_PARAM_TYPE_REAL32),
        "RTL_ALT": (1500.0, M.MAV_PARAM_TYPE_INT32),
        "LAND_SPEED": (50.0, M.MAV_PARAM_TYPE_INT16),
        "ANGLE_MAX": (3500.0, M.MAV_PARAM_TYPE_INT16),
        "FENCE_ENABLE": (0.0, M.MAV_PARAM_TYPE_INT8),
        "FENCE_ACTION": (1.0, M.MAV_PARAM_TYPE_INT8),
        "GUID_TIMEOUT": (3.0, M.MAV_PARAM_TYPE_REAL32),
        "MAV_SYSID": (1.0, M.MAV_PARAM_TYPE_INT16),
        "BATT_CAPACITY": (3300.0, M.MAV_PARAM_TYPE_INT32),
    }
    for name, (value, kind) in expect.items():
        assert (p[name].param_value, p[name].param_type) == (pytest.approx(value), kind), name


def test_px4_int32_parameters_are_sent_bytewise() -> None:
    """PX4 puts an INT32's bits in PARAM_VALUE's float (PARAM_ENCODE_BYTEWISE); it takes them
    so from QGroundControl, and a REAL32 PARAM_SET (MAVProxy's) as its number."""
    px4 = SimVehicle("px4")
    p = listing(px4)
    assert p["GF_ACTION"].param_type == M.MAV_PARAM_TYPE_INT32 and as_int(p["GF_ACTION"].param_value) == 2
    raw = struct.unpack("<f", struct.pack("<i", 3))[0]
    px4.deliver(px4.client.param_set_encode(1, 1, b"GF_ACTION", raw, M.MAV_PARAM_TYPE_INT32))
    assert as_int(px4.last("PARAM_VALUE").param_value) == 3 and px4.ap.settings.fence_action == 3
    px4.deliver(px4.client.param_set_encode(1, 1, b"GF_ACTION", 5.0, M.MAV_PARAM_TYPE_REAL32))
    assert px4.ap.settings.fence_action == 5


def test_a_parameter_drives_the_behaviour_it_names() -> None:
    """WPNAV_SPEED (cm/s) is ArduPilot's cruise speed and its GUIDED limit; RTL_ALT (cm) its
    return height; MPC_XY_CRUISE PX4's cruise speed."""
    ap = SimVehicle("ardupilot")
    for name, value in ((b"WPNAV_SPEED", 350.0), (b"RTL_ALT", 2500.0)):
        ap.deliver(ap.client.param_set_encode(1, 1, name, value, M.MAV_PARAM_TYPE_REAL32))
    assert ap.ap.settings.cruise_speed == pytest.approx(3.5)
    assert ap.vehicle.model.params.limits.max_speed == pytest.approx(3.5)
    assert ap.ap.settings.rtl_alt_m == pytest.approx(25.0)
    px4 = SimVehicle("px4")
    px4.deliver(px4.client.param_set_encode(1, 1, b"MPC_XY_CRUISE", 7.0, M.MAV_PARAM_TYPE_REAL32))
    assert px4.ap.settings.cruise_speed == pytest.approx(7.0) and px4.vehicle.model.params.limits.max_speed == 12.0


def test_unknown_and_read_only_names_are_refused(sim: SimVehicle) -> None:
    name = b"MPC_XY_P" if sim.ap.persona.name == "ardupilot" else b"WPNAV_SPEED"
    sim.sent.clear()
    sim.deliver(sim.client.param_set_encode(1, 1, name, 1.0, M.MAV_PARAM_TYPE_REAL32))
    assert not [m for m in sim.sent if m.get_type() == "PARAM_VALUE"]  # no such parameter: no answer
    ident = b"MAV_SYSID" if sim.ap.persona.name == "ardupilot" else b"MAV_SYS_ID"
    sim.deliver(sim.client.param_set_encode(1, 1, ident, 7.0, M.MAV_PARAM_TYPE_REAL32))
    assert sim.last("PARAM_VALUE").param_value in (1.0, struct.unpack("<f", struct.pack("<i", 1))[0])
    assert f"{ident.decode()} is read-only" in sim.texts()


def test_arming_check_0_skips_ardupilots_prearm_checks() -> None:
    ap = SimVehicle("ardupilot")
    ap.set_mode(4)
    assert ap.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED  # ArduCopter's answer
    assert "Arm: Need Position Estimate" in ap.texts()
    ap.deliver(ap.client.param_set_encode(1, 1, b"ARMING_CHECK", 0.0, M.MAV_PARAM_TYPE_INT32))
    assert ap.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED


# -------------------------------------------------------------------------------------- files
MAVPROXY_FILE = """\
# saved by MAVProxy
WPNAV_SPEED      500.000000
WPNAV_RADIUS     150.000000
ANGLE_MAX,3000
RTL_ALT          2000
FENCE_ENABLE     1
"""
QGC_FILE = """\
# Onboard parameters for Vehicle 1
#
# Stack: PX4 Pro
# Vehicle-Id Component-Id Name Value Type
1\t1\tMPC_XY_CRUISE\t8.000000000000000000\t9
1\t1\tNAV_ACC_RAD\t4.000000000000000000\t9
1\t1\tGF_ACTION\t3\t6
1\t1\tMIS_TAKEOFF_ALT\t4.500000000000000000\t9
"""


@pytest.mark.parametrize(("persona", "text"), [("ardupilot", MAVPROXY_FILE), ("px4", QGC_FILE)])
def test_a_parameter_file_loads_at_boot_and_reads_back(tmp_path: Path, persona: str, text: str) -> None:
    path = tmp_path / ("copter.parm" if persona == "ardupilot" else "vehicle.params")
    path.write_text(text)
    cfg = VehicleProcessConfig(vehicle=VehicleOptions(persona=persona, params=path, bind=("127.0.0.1", 0)))
    sim = SimVehicle(persona, params=cfg.vehicle_config(cfg.vehicle).params)
    got = listing(sim)
    assert_reads_back(got, parse(text, persona), persona)
    table = PX4_SPECS if persona == "px4" else ARDUPILOT_SPECS
    specs = {s.name: s for s in table}
    saved = dump([(specs[n], v) for n, v in parse(text, persona)], persona)
    assert parse(saved, persona) == parse(text, persona)  # what a GCS saves, it loads again


@pytest.mark.parametrize("persona", ["px4", "ardupilot"])
def test_a_file_loaded_over_mavlink_reads_back(persona: str) -> None:
    """As MAVProxy's ``param load`` does: a PARAM_SET a line, then the list read back."""
    text = MAVPROXY_FILE if persona == "ardupilot" else QGC_FILE
    sim = SimVehicle(persona)
    for name, value in parse(text, persona):
        sim.deliver(sim.client.param_set_encode(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32))
    got = listing(sim)
    assert_reads_back(got, parse(text, persona), persona)


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("WPNAV_SPEED 500\nMPC_XY_P 1\n", "params:2: MPC_XY_P is not a ardupilot parameter"),
        ("WPNAV_SPEED fast\n", "params:1: WPNAV_SPEED: 'fast' is not a number"),
        ("WPNAV_SPEED nan\n", "params:1: WPNAV_SPEED: 'nan' is not finite"),
        ("WPNAV_SPEED 1 2\n", "params:1: expected NAME VALUE"),
    ],
)
def test_a_bad_file_is_refused_naming_its_line(tmp_path: Path, text: str, says: str) -> None:
    path = tmp_path / "params"
    path.write_text(text)
    with pytest.raises(ConfigError, match=says):
        load(path, "ardupilot")


def test_a_value_out_of_range_fails_the_boot() -> None:
    with pytest.raises(ValueError, match=r"WPNAV_SPEED = 5000: WPNAV_SPEED must be in \[20, 2000\]"):
        SimVehicle("ardupilot", params=(("WPNAV_SPEED", 5000.0),))


# -------------------------------------------------------------------------------------- versions
@pytest.mark.parametrize(
    ("persona", "version", "encoding"),
    [
        ("px4", (1, 16, 2, M.FIRMWARE_VERSION_TYPE_OFFICIAL), M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE),
        ("ardupilot", (4, 7, 0, M.FIRMWARE_VERSION_TYPE_DEV), M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT),
    ],
)
def test_autopilot_version_is_the_personas_release(persona: str, version: tuple, encoding: int) -> None:
    """The release each persona follows, the one its conformance transcript was recorded from."""
    sim = SimVehicle(persona)
    assert sim.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
    v = sim.last("AUTOPILOT_VERSION")
    sw = v.flight_sw_version
    assert ((sw >> 24) & 0xFF, (sw >> 16) & 0xFF, (sw >> 8) & 0xFF, sw & 0xFF) == version
    for bit in (
        encoding,
        M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
        M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
        M.MAV_PROTOCOL_CAPABILITY_FTP,
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
    ):
        assert v.capabilities & bit, bit
    for unsupported in (
        M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
        M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT,
        M.MAV_PROTOCOL_CAPABILITY_TERRAIN,
    ):
        assert not v.capabilities & unsupported, unsupported


def test_docs_personas_lists_every_parameter_served() -> None:
    doc = (Path(__file__).resolve().parent.parent / "docs" / "personas.md").read_text()
    for spec in PX4_SPECS + ARDUPILOT_SPECS:
        if not spec.name.startswith("SIM_"):
            assert f"| {spec.name} |" in doc, spec.name
