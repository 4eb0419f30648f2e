"""The parameter protocol of one vehicle, as a ground station sees it: PARAM_REQUEST_LIST (a
paced stream of the whole table), PARAM_REQUEST_READ, PARAM_SET (answered with the value now in
force), the parameters set at boot, and ArduPilot's parameter file over MAVFTP
(``@PARAM/param.pck``, with each parameter's boot value as its default)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink

from vehicles.autopilot.flight import Autopilot
from vehicles.autopilot.ftp import PARAM_FILE, FtpServer, pack_params
from vehicles.autopilot.mavlink_params import ParameterTable
from vehicles.mavlink.link import MavlinkLink

M = mavlink
PARAMS_PER_BURST = 10
"""PARAM_VALUEs sent per pass of the loop (each telemetry moment) while a list streams."""


class ParamHost(Protocol):
    """What the protocol reaches of the vehicle (``vehicles.vehicle.Vehicle``)."""

    autopilot: Autopilot
    link: MavlinkLink

    def send(self, msg: mavlink.MAVLink_message) -> None: ...

    def warn(self, text: str, severity: int = M.MAV_SEVERITY_WARNING) -> None: ...


class ParamServer:
    """The parameter messages and MAVFTP of one vehicle, over its ``ParameterTable``."""

    def __init__(self, vehicle: ParamHost, system_id: int, boot: tuple[tuple[str, float], ...]) -> None:
        """``boot``: parameters set at boot, in the persona's names; ``ValueError`` naming the
        first one refused."""
        self.v = vehicle
        self.table = ParameterTable(vehicle.autopilot, system_id)
        self.table.align()
        self._load(boot)
        self._defaults = {spec.name: self.table.get(spec) for spec in self.table.specs}
        """Each parameter's value at boot: its default in ``@PARAM/param.pck?withdefaults=1``."""
        self._stream: int | None = None
        """The next index of a streaming PARAM_REQUEST_LIST answer; None when none streams."""
        self.ftp = FtpServer(self._ftp_file, self._ftp_send)
        self._ftp_peer = (0, 0)

    @property
    def handlers(self) -> dict[str, Callable[[mavlink.MAVLink_message], None]]:
        return {
            "PARAM_REQUEST_LIST": self.on_list,
            "PARAM_REQUEST_READ": self.on_read,
            "PARAM_SET": self.on_set,
            "FILE_TRANSFER_PROTOCOL": self.on_ftp,
        }

    def __len__(self) -> int:
        return len(self.table)

    def _load(self, values: tuple[tuple[str, float], ...]) -> None:
        for name, value in values:
            spec = self.table.spec(name=name)
            reason = f"no parameter {name}" if spec is None else self.table.set(spec, value)
            if reason:
                raise ValueError(f"parameter {name} = {value:g}: {reason}")

    def on_list(self, msg: mavlink.MAVLink_message) -> None:
        """Start (or restart, as PX4 does) the paced stream of the whole table: ``send_burst``
        sends ``PARAMS_PER_BURST`` at a time, so a flood of requests costs no more than one."""
        self._stream = 0

    def send_burst(self) -> None:
        """The next burst of a requested parameter list, if one is streaming."""
        if self._stream is None:
            return
        end = min(self._stream + PARAMS_PER_BURST, len(self.table))
        for i in range(self._stream, end):
            self.v.send(self.table.value_message(self.v.link.mav, self.table.at(i)))
        self._stream = None if end == len(self.table) else end

    def on_read(self, msg: mavlink.MAVLink_message) -> None:
        name = _param_name(msg.param_id)
        t = self.table
        spec = t.spec(index=msg.param_index) if msg.param_index >= 0 else t.spec(name=name)
        if spec is None:
            self.v.warn(f"unknown parameter {name}")
            return
        self.v.send(t.value_message(self.v.link.mav, spec))

    def on_set(self, msg: mavlink.MAVLink_message) -> None:
        name = _param_name(msg.param_id)
        t = self.table
        spec = t.spec(name=name)
        if spec is None:
            self.v.warn(f"unknown parameter {name}")
            return
        reason = t.set(spec, t.decode(spec, float(msg.param_value), msg.param_type))
        if reason:
            self.v.warn(reason)
        self.v.send(t.value_message(self.v.link.mav, spec))  # the value now in force

    def on_ftp(self, msg: mavlink.MAVLink_message) -> None:
        self._ftp_peer = (msg.get_srcSystem(), msg.get_srcComponent())
        self.ftp.handle(bytes(msg.payload), self.v.autopilot.now_ns)

    def _ftp_send(self, payload: bytes) -> None:
        self.v.send(self.v.link.mav.file_transfer_protocol_encode(0, *self._ftp_peer, payload))

    def _ftp_file(self, path: str) -> bytes | None:
        """ArduPilot's parameter file (``vehicles.autopilot.ftp``); no other file exists."""
        name, _, query = path.partition("?")
        if name != PARAM_FILE or self.v.autopilot.persona.name != "ardupilot":
            return None
        t = self.table
        values = ((s, t.get(s), self._defaults[s.name]) for s in t.specs)
        return pack_params(values, with_defaults=query == "withdefaults=1")


def _param_name(raw: str | bytes) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0]
