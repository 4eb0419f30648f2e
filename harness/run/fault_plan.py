"""The scenario's faults as the processes of a run are told them: a vehicle's ``FaultPlan`` (its
link, GPS and battery, played on its simulated time), an agent's radio faults, and the name a
fault has in the run's events and summary (docs/faults.md)."""

from __future__ import annotations

from agents.scenario import Scenario, TimelineEvent
from contracts.faults import BatteryFault, FaultPlan, GpsLoss, LinkFault, Window
from contracts.units import NS

VEHICLE_FAULTS = ("link", "gps_loss", "battery")
"""Played inside the vehicle process, from its FaultPlan."""


def window(e: TimelineEvent) -> Window:
    assert e.at_s is not None and e.fault is not None
    start = int(round(e.at_s * NS))
    return Window(start, None if e.fault.for_s is None else start + int(round(e.fault.for_s * NS)))


def link_fault(e: TimelineEvent) -> LinkFault:
    assert e.fault is not None
    return LinkFault(window(e), e.fault.drop, int(round(e.fault.delay_ms * 1e6)))


def plan_of(scenario: Scenario, vehicle: int) -> FaultPlan | None:
    """The faults vehicle ``vehicle``'s process plays (its link, GPS, battery); None if none."""
    mine = [e for e in scenario.faults if e.action in VEHICLE_FAULTS and vehicle in e.vehicles]
    if not mine:
        return None
    return FaultPlan(
        link=tuple(link_fault(e) for e in mine if e.action == "link"),
        gps=tuple(GpsLoss(window(e)) for e in mine if e.action == "gps_loss"),
        battery=tuple(
            BatteryFault(window(e).start_ns, e.fault.level) for e in mine if e.action == "battery" and e.fault
        ),
    )


def radio_faults(scenario: Scenario, agent: int) -> tuple[LinkFault, ...]:
    return tuple(link_fault(e) for e in scenario.faults if e.action == "radio" and agent in e.vehicles)


def describe(e: TimelineEvent) -> dict:
    """A fault as the run's event and summary name it."""
    assert e.fault is not None
    f = e.fault
    out: dict = {"at_s": e.at_s, "action": e.action, "vehicles": list(e.vehicles)}
    if e.action in ("kill", "freeze"):
        out["process"] = f.process
    if f.for_s is not None:
        out["for_s"] = f.for_s
    if e.action in ("link", "radio"):
        out.update(drop_percent=100.0 * f.drop, delay_ms=f.delay_ms)
    if e.action == "battery":
        out["level_percent"] = 100.0 * f.level
    return out
