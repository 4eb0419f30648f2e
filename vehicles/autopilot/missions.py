"""The MAVLink mission protocol of one vehicle, both directions, for missions, fences and rally
points (https://mavlink.io/en/services/mission.html).

Upload: MISSION_COUNT, then the vehicle asks for each item with MISSION_REQUEST_INT (again when
one is late: every ``RETRY_S``, for up to ``TIMEOUT_S``), checks it at the edge
(``mission_items.check``) and ends with MISSION_ACK. Download: MISSION_REQUEST_LIST, MISSION_COUNT,
then one MISSION_ITEM_INT per MISSION_REQUEST_INT (MISSION_ITEM for the float MISSION_REQUEST).
MISSION_CLEAR_ALL clears; MISSION_SET_CURRENT moves the mission on. While it flies, the vehicle
reports MISSION_CURRENT when the item changes and MISSION_ITEM_REACHED for each item reached.

ArduPilot keeps home as item 0 of the mission list: a download's item 0 is home wherever the
upload put it, and the flight starts at item 1. PX4's list is the upload's alone.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink

from contracts.geo import Home
from contracts.units import NS
from vehicles.autopilot.fence import zones
from vehicles.autopilot.flight import Autopilot
from vehicles.autopilot.mission_items import FENCE, MAX_ITEMS, MISSION, MISSION_TYPES, RALLY, Item, check, check_list
from vehicles.autopilot.navigator import Navigator
from vehicles.autopilot.personas import Mode
from vehicles.mavlink.link import MavlinkLink

M = mavlink
RETRY_S = 0.5
"""An item not come this long after its request is asked for again."""
TIMEOUT_S = 5.0
"""An upload with no item for this long is cancelled (PX4's protocol timeout)."""
TYPE_ALL = M.MAV_MISSION_TYPE_ALL


class MissionHost(Protocol):
    """What the protocol reaches of the vehicle (``vehicles.vehicle.Vehicle``)."""

    autopilot: Autopilot
    link: MavlinkLink

    @property
    def home(self) -> Home: ...

    def send(self, msg: mavlink.MAVLink_message) -> None: ...

    def warn(self, text: str, severity: int = M.MAV_SEVERITY_WARNING) -> None: ...


@dataclass
class Upload:
    """An upload in progress."""

    partner: tuple[int, int]
    """(system, component) of the uploader."""
    mission_type: int
    count: int
    started_ns: int
    items: list[Item] = field(default_factory=list)
    asked_ns: int = 0
    heard_ns: int = 0


class MissionServer:
    """The three stored lists of a vehicle and the transfers of them."""

    def __init__(self, vehicle: MissionHost) -> None:
        self.v = vehicle
        self.lists: dict[int, tuple[Item, ...]] = {t: () for t in MISSION_TYPES}
        self.upload: Upload | None = None
        self._reported: tuple[int, int, int] | None = None

    @property
    def handlers(self) -> dict[str, Callable[[mavlink.MAVLink_message], None]]:
        return {
            "MISSION_COUNT": self.on_count,
            "MISSION_ITEM_INT": self.on_item,
            "MISSION_ITEM": self.on_item,
            "MISSION_REQUEST_LIST": self.on_request_list,
            "MISSION_REQUEST_INT": self.on_request,
            "MISSION_REQUEST": self.on_request,
            "MISSION_CLEAR_ALL": self.on_clear,
            "MISSION_SET_CURRENT": self.on_set_current,
        }

    @property
    def _ardupilot_home(self) -> bool:
        return self.v.autopilot.persona.home_is_mission_item_0

    # ------------------------------------------------------------------ upload
    def on_count(self, msg: mavlink.MAVLink_message) -> None:
        partner, kind = (msg.get_srcSystem(), msg.get_srcComponent()), msg.mission_type
        if kind not in MISSION_TYPES:
            return self._ack(partner, kind, M.MAV_MISSION_UNSUPPORTED)
        busy = self.upload
        if busy is not None and (busy.partner != partner or busy.mission_type != kind):
            self.v.warn("Mission upload denied: another upload is in progress")
            return self._ack(partner, kind, M.MAV_MISSION_DENIED)
        if msg.count > MAX_ITEMS:
            return self._ack(partner, kind, M.MAV_MISSION_NO_SPACE)
        if msg.count == 0:
            self.upload = None
            self._commit(kind, [])
            return self._ack(partner, kind, M.MAV_MISSION_ACCEPTED)
        now = self.v.autopilot.now_ns
        self.upload = Upload(partner, kind, msg.count, now, heard_ns=now)
        self._ask()

    def on_item(self, msg: mavlink.MAVLink_message) -> None:
        up = self.upload
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        if up is None or up.partner != partner or up.mission_type != msg.mission_type:
            return
        if msg.seq != len(up.items):
            if msg.seq > len(up.items):
                self._ask()  # one was lost: ask again for the one missing
            return  # a repeat of one already stored
        item = Item.from_message(msg)
        home_slot = self._ardupilot_home and up.mission_type == MISSION and msg.seq == 0
        result = None if home_slot else check(item, up.mission_type, self.v.home)  # item 0 becomes home
        if result is not None:
            self.upload = None
            self.v.warn(f"Mission item {msg.seq} refused: command {item.command}, frame {item.frame}")
            return self._ack(partner, up.mission_type, result)
        up.items.append(item)
        up.heard_ns = self.v.autopilot.now_ns
        if len(up.items) < up.count:
            return self._ask()
        self.upload = None
        problem = check_list(up.items, up.mission_type)
        if problem:
            self.v.warn(f"Mission refused: {problem}")
            return self._ack(partner, up.mission_type, M.MAV_MISSION_INVALID)
        self._commit(up.mission_type, up.items)
        self._ack(partner, up.mission_type, M.MAV_MISSION_ACCEPTED)
        if self._ardupilot_home:
            self.v.autopilot.say(M.MAV_SEVERITY_INFO, "Flight plan received")

    def _ask(self) -> None:
        up = self.upload
        assert up is not None
        up.asked_ns = self.v.autopilot.now_ns
        self.v.send(self.v.link.mav.mission_request_int_encode(*up.partner, len(up.items), up.mission_type))

    def poll(self) -> None:
        """Once an update: ask again for a late item, cancel a stalled upload, and report the
        mission's progress."""
        up, now = self.upload, self.v.autopilot.now_ns
        if up is not None:
            if now - up.heard_ns > TIMEOUT_S * NS:
                self.upload = None
                self.v.warn("Mission upload timed out")
                self._ack(up.partner, up.mission_type, M.MAV_MISSION_OPERATION_CANCELLED)
            elif now - up.asked_ns > RETRY_S * NS:
                self._ask()
        self._report()

    def _commit(self, kind: int, items: list[Item]) -> None:
        ap, home = self.v.autopilot, self.v.home
        self.lists[kind] = tuple(items)
        if kind == FENCE:
            ap.failsafes.zones = zones(items, home)
        elif kind == RALLY:
            ap.rally_points = tuple((n, e) for n, e, _ in (i.local(home) for i in items))
        else:
            first = 1 if self._ardupilot_home else 0
            radius_from_item = not self._ardupilot_home
            ap.mission.load(Navigator(tuple(items), home, first, radius_from_item) if items else None)
            self._reported = None
            if ap.mode is Mode.MISSION and ap.armed and not ap.on_ground and items:
                ap.mission.start()

    # ------------------------------------------------------------------ download
    def on_request_list(self, msg: mavlink.MAVLink_message) -> None:
        kind = msg.mission_type
        if kind not in MISSION_TYPES:
            return self._ack((msg.get_srcSystem(), msg.get_srcComponent()), kind, M.MAV_MISSION_UNSUPPORTED)
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        self.v.send(self.v.link.mav.mission_count_encode(*target, len(self.lists[kind]), kind))

    def on_request(self, msg: mavlink.MAVLink_message) -> None:
        kind, seq = msg.mission_type, msg.seq
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        stored = self.lists.get(kind, ())
        if not 0 <= seq < len(stored):
            return self._ack(target, kind, M.MAV_MISSION_INVALID_SEQUENCE)
        item = self._home_item() if kind == MISSION and seq == 0 and self._ardupilot_home else stored[seq]
        current = seq == self.current_seq
        build = item.int_message if msg.get_type() == "MISSION_REQUEST_INT" else item.float_message
        self.v.send(build(self.v.link.mav, target, seq, kind, current))

    def _home_item(self) -> Item:
        """Item 0 of ArduPilot's list: home, where the vehicle was armed."""
        lat_deg, lon_deg, alt_m = self.v.home.to_global(*self.v.autopilot.home_ne, 0.0)
        lat, lon = round(lat_deg * 1e7), round(lon_deg * 1e7)
        return Item(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL, (0.0, 0.0, 0.0, 0.0), lat, lon, alt_m)

    def on_clear(self, msg: mavlink.MAVLink_message) -> None:
        kinds = MISSION_TYPES if msg.mission_type == TYPE_ALL else (msg.mission_type,)
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        if not set(kinds) <= set(MISSION_TYPES):
            return self._ack(target, msg.mission_type, M.MAV_MISSION_UNSUPPORTED)
        for kind in kinds:
            self._commit(kind, [])
        self._ack(target, msg.mission_type, M.MAV_MISSION_ACCEPTED)

    # ------------------------------------------------------------------ progress
    @property
    def current_seq(self) -> int:
        nav = self.v.autopilot.mission.navigator
        return 0 if nav is None else min(nav.current, max(len(nav.items) - 1, 0))

    def set_current(self, seq: int) -> bool:
        nav = self.v.autopilot.mission.navigator
        if nav is None or not nav.set_current(seq):
            return False
        self._report(force=True)
        return True

    def on_set_current(self, msg: mavlink.MAVLink_message) -> None:
        if not self.set_current(msg.seq):
            self.v.warn(f"Mission item {msg.seq} does not exist")

    def _report(self, force: bool = False) -> None:
        nav = self.v.autopilot.mission.navigator
        if nav is None:
            return
        while nav.reached:
            seq = nav.reached.popleft()
            self.v.send(self.v.link.mav.mission_item_reached_encode(seq))
        current = self.current_message()
        key = (current.seq, current.mission_state, current.mission_mode)
        if force or key != self._reported:
            self._reported = key
            self.v.send(current)

    def current_message(self) -> mavlink.MAVLink_message:
        """MISSION_CURRENT: the current item, the list's length, the mission's state."""
        ap = self.v.autopilot
        nav = ap.mission.navigator
        if nav is None:
            return self.v.link.mav.mission_current_encode(0, 0, M.MISSION_STATE_NO_MISSION, 0)
        if ap.mission.running:
            state = M.MISSION_STATE_ACTIVE
        elif nav.finished:
            state = M.MISSION_STATE_COMPLETE
        else:
            state = M.MISSION_STATE_NOT_STARTED if nav.current == nav.first else M.MISSION_STATE_PAUSED
        mode = 1 if ap.mode is Mode.MISSION else 2
        return self.v.link.mav.mission_current_encode(self.current_seq, len(nav.items), state, mode)

    def _ack(self, target: tuple[int, int], kind: int, result: int) -> None:
        self.v.send(self.v.link.mav.mission_ack_encode(*target, result, kind))


__all__ = ["RETRY_S", "TIMEOUT_S", "MissionServer"]
