"""The timeline of a scenario: new targets, payload drops and faults, each at a time or on arrival."""

from __future__ import annotations

from typing import Any

from agents.scenario.fields import FieldReader, is_index
from agents.scenario.model import ACTIONS, FAULTS, PROCESSES, Environment, Fault, TimelineEvent

MAX_FREEZE_S = 600.0
FAULT_TAKES = {
    "kill": {"process"},
    "freeze": {"process", "for_s"},
    "link": {"drop_percent", "delay_ms", "for_s"},
    "radio": {"drop_percent", "delay_ms", "for_s"},
    "gps_loss": {"for_s"},
    "battery": {"level_percent"},
}
"""The fields each fault action takes, beside action, at_s and vehicles."""
FAULT_FIELDS = set().union(*FAULT_TAKES.values())


class TimelineReader(FieldReader):
    """The ``[[timeline]]`` entries."""

    def timeline(self, events: Any, env: Environment, count: int) -> list[TimelineEvent]:
        if not isinstance(events, list) or not all(isinstance(e, dict) for e in events):
            self.fail("timeline", "must be an array of tables ([[timeline]])")
            return []
        return [self.timeline_event(e, f"timeline[{i}]", env, count) for i, e in enumerate(events)]

    def timeline_event(self, e: dict, path: str, env: Environment, count: int) -> TimelineEvent:
        self.known(e, path, {"action", "at_s", "on", "vehicles", "targets", *FAULT_FIELDS})
        action = self.choice(e, path, "action", None, ACTIONS)
        at_s = None
        if ("at_s" in e) == ("on" in e):
            self.fail(path, 'give either at_s = SECONDS or on = "arrival"')
        elif "at_s" in e:
            at_s = self.number(e, path, "at_s", positive=True)
        else:
            self.choice(e, path, "on", None, ("arrival",))
        ids = e.get("vehicles", list(range(count)))
        if not isinstance(ids, list) or not ids or not all(is_index(v) and 0 <= v < count for v in ids):
            self.fail(f"{path}.vehicles", f"must list vehicle indices in 0..{count - 1}, got {ids!r}")
            ids = []
        points = e.get("targets", [])
        if not isinstance(points, list):
            self.fail(f"{path}.targets", f"must be an array of [north, east] points, got {points!r}")
            points = []
        targets = tuple(self.point(p, f"{path}.targets[{k}]", env) for k, p in enumerate(points))
        if action == "new_target" and len(targets) != len(ids):
            self.fail(f"{path}.targets", f"needs one target per listed vehicle ({len(ids)}), got {len(targets)}")
        if action != "new_target" and targets:
            self.fail(f"{path}.targets", f"{action} takes no targets")
        fault = self.fault(e, path, action) if action in FAULTS else None
        if fault is None:
            for key in FAULT_FIELDS & set(e):
                self.fail(f"{path}.{key}", f"{action} takes no {key}")
        elif fault.process == "recorder":
            ids = []
        return TimelineEvent(action=action, at_s=at_s, vehicles=tuple(ids), targets=targets, fault=fault)

    def fault(self, e: dict, path: str, action: str) -> Fault:
        """The fields of a fault event: each action takes its own (``Fault``), and a time."""
        if "on" in e:
            self.fail(f"{path}.on", "a fault happens at a time: give at_s")
        takes = FAULT_TAKES[action]
        for key in FAULT_FIELDS & (set(e) - takes):
            self.fail(f"{path}.{key}", f"{action} takes no {key} (it takes {', '.join(sorted(takes)) or 'none'})")
        if action in ("kill", "freeze"):
            process = self.choice(e, path, "process", None, PROCESSES)
            if process == "recorder" and "vehicles" in e:
                self.fail(f"{path}.vehicles", "the recorder is one process: give no vehicles")
            if process != "recorder" and "vehicles" not in e:
                self.fail(f"{path}.vehicles", f"required: whose {process} to {action}")
            for_s = self.number(e, path, "for_s", None, hi=MAX_FREEZE_S, positive=True) if action == "freeze" else None
            return Fault(process=process, for_s=for_s)
        if "vehicles" not in e:
            self.fail(f"{path}.vehicles", f"required: which vehicles the {action} strikes")
        for_s = self.number(e, path, "for_s", positive=True) if "for_s" in e else None
        if action == "battery":
            return Fault(level=self.number(e, path, "level_percent", None, 0.0, 100.0) / 100.0)
        if action == "gps_loss":
            return Fault(for_s=for_s)
        drop = self.number(e, path, "drop_percent", 0.0, 0.0, 100.0) / 100.0
        delay = self.number(e, path, "delay_ms", 0.0, 0.0, 60_000.0)
        if drop == 0.0 and delay == 0.0:
            self.fail(path, f"a {action} fault needs drop_percent > 0 or delay_ms > 0")
        return Fault(for_s=for_s, drop=drop, delay_ms=delay)
