"""A vehicle driven in simulated time by the test itself: the real ``Vehicle`` code, no waiting.

Messages go in through the real parser and dispatch; what the vehicle sends is collected.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from contracts.units import NS
from vehicles.autopilot.flight import Autopilot
from vehicles.vehicle import Vehicle, VehicleConfig

M = mavlink


class ManualClock:
    """A clock that only moves when the test says so."""

    def __init__(self) -> None:
        self.t = 0

    def now_ns(self) -> int:
        return self.t

    def wait(self, until_ns: int) -> None:
        self.t = max(self.t, until_ns)


class SimVehicle:
    def __init__(self, persona: str = "px4", **config: Any) -> None:
        self.clock = ManualClock()
        cfg = VehicleConfig(persona=persona, bind_host="127.0.0.1", bind_port=0, target_port=9, **config)
        self.vehicle = Vehicle(cfg, clock=self.clock)
        self.sent: list[mavlink.MAVLink_message] = []
        self.vehicle.link.send = self._sent_msg  # type: ignore[method-assign]
        self.vehicle.link.send_frame = self._sent_frame  # type: ignore[method-assign]
        self._out_parser = M.MAVLink(None)
        self.client = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self._parser = M.MAVLink(None)
        self._until = 0

    def _sent_msg(self, msg: mavlink.MAVLink_message) -> None:
        self.sent.append(msg)

    def _sent_frame(self, frame: bytes) -> None:
        """A frame that went out through the link's faults (``Vehicle.send`` encodes those itself)."""
        self.sent.extend(self._out_parser.parse_buffer(frame) or [])

    def close(self) -> None:
        self.vehicle.link.close()

    @property
    def ap(self) -> Autopilot:
        return self.vehicle.autopilot

    def deliver(self, msg: mavlink.MAVLink_message) -> None:
        """As the process loop does with an arriving datagram: handle it, then re-plan."""
        frame = msg.pack(self.client)
        for parsed in self._parser.parse_buffer(frame) or []:
            self.vehicle.handle(parsed)
        self.vehicle.replan(self.clock.t)

    def run(self, seconds: float) -> None:
        """Advance ``seconds`` of simulated time, visiting every event the vehicle schedules."""
        self._until += int(round(seconds * NS))
        while (event := self.vehicle.next_event_ns()) <= self._until:
            self.clock.t = max(self.clock.t, event)
            self.vehicle.step_to(self.clock.t)
        self.clock.t = self._until

    def run_until(self, condition: Callable[[], object], timeout_s: float) -> float:
        """Tick until ``condition()``; returns the simulated seconds it took."""
        start = self.clock.t
        while not condition():
            if self.clock.t - start > timeout_s * NS:
                raise AssertionError(f"condition not met within {timeout_s} simulated s")
            self._until = self.clock.t
            self.run(0.01)
        return (self.clock.t - start) / NS

    def command(self, command: int, *params: float, target: int = 1) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.sent.clear()
        self.deliver(self.client.command_long_encode(target, 1, command, 0, *p))
        acks = [m for m in self.sent if m.get_type() == "COMMAND_ACK" and m.command == command]
        assert len(acks) == 1, f"expected one ACK, got {acks}"
        return acks[0].result

    def set_mode(self, main: int, sub: int = 0) -> int:
        return self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def velocity(
        self,
        vn: float,
        ve: float,
        vd: float,
        frame: int = M.MAV_FRAME_LOCAL_NED,
        mask: int = 3527,
        yaw: float = 0.0,
        yaw_rate: float = 0.0,
    ) -> None:
        self.deliver(
            self.client.set_position_target_local_ned_encode(
                0, 1, 1, frame, mask, 0.0, 0.0, 0.0, vn, ve, vd, 0.0, 0.0, 0.0, yaw, yaw_rate
            )
        )

    def stream(
        self,
        seconds: float,
        vn: float,
        ve: float = 0.0,
        vd: float = 0.0,
        frame: int = M.MAV_FRAME_LOCAL_NED,
        mask: int = 3527,
        yaw: float = 0.0,
        yaw_rate: float = 0.0,
    ) -> None:
        """Send a velocity setpoint every 50 ms (MAVSDK's 20 Hz) for ``seconds``."""
        for _ in range(int(round(seconds / 0.05))):
            self.velocity(vn, ve, vd, frame=frame, mask=mask, yaw=yaw, yaw_rate=yaw_rate)
            self.run(0.05)

    def enter_offboard(self, vn: float = 0.0, ve: float = 0.0, vd: float = 0.0) -> None:
        """Take off, send a first setpoint, switch to OFFBOARD (PX4's order)."""
        self.take_off()
        self.velocity(vn, ve, vd)
        assert self.set_mode(6) == M.MAV_RESULT_ACCEPTED

    def texts(self) -> list[str]:
        return [m.text for m in self.sent if m.get_type() == "STATUSTEXT"]

    def last(self, mtype: str) -> mavlink.MAVLink_message:
        msgs = [m for m in self.sent if m.get_type() == mtype]
        assert msgs, f"no {mtype} sent"
        return msgs[-1]

    def take_off(self, height: float = math.nan) -> None:
        self.run(1.5)  # estimator ready
        assert self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert self.command(M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), height) == M.MAV_RESULT_ACCEPTED
        self.run_until(lambda: self.ap.landed_state == M.MAV_LANDED_STATE_IN_AIR, 20)
