"""The facts of one run of ``swarm run``: written by the run into its recording (the ``run``
metadata record), read back by ``swarm rerun``, process replay and ``swarm plot``.

They are the deterministic facts: the same in every run of one scenario and seed (the run id
and the software version aside, which ``swarm diff`` ignores). What differs from run to run
(host, pids, wall time) is the ``run_facts`` record beside it, which nothing reads back.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from contracts.errors import HarnessError

METADATA_NAME = "run"
"""The recording's metadata record that holds ``RunFacts``."""
Clock = Literal["lockstep", "realtime"]


class RunFactsError(HarnessError):
    """A recording's ``run`` record is missing a fact or holds one that does not parse."""


@dataclass(frozen=True)
class RunFacts:
    """One run's facts, each one string in the metadata record."""

    scenario: str
    """The scenario's name."""
    seed: int
    clock: Clock
    software_version: str
    period_s: float
    """The decision period (the lockstep tick), s."""
    duration_s: float
    """The simulated duration the run was given (``swarm run --duration`` overrides the file's), s."""
    group_size: int
    """Vehicles per vehicle process and agents per agent process."""
    vehicles: int
    policy: str
    """The policy spec the scenario names (a re-run with another actor file still names this)."""
    run_id: str
    """The run's key prefix ``swarm/<run_id>/``."""

    @property
    def lockstep(self) -> bool:
        return self.clock == "lockstep"

    def to_metadata(self) -> dict[str, str]:
        return {
            "scenario": self.scenario,
            "seed": str(self.seed),
            "clock": self.clock,
            "software_version": self.software_version,
            "period_s": repr(self.period_s),
            "duration_s": repr(self.duration_s),
            "group_size": str(self.group_size),
            "vehicles": str(self.vehicles),
            "policy": self.policy,
            "run_id": self.run_id,
        }

    @classmethod
    def from_metadata(cls, values: dict[str, str]) -> RunFacts:
        """The facts of a ``run`` record; ``RunFactsError`` naming the fact that is missing or bad."""
        try:
            clock = values["clock"]
            if clock not in ("lockstep", "realtime"):
                raise ValueError(f"clock must be lockstep or realtime, got {clock!r}")
            return cls(
                scenario=values["scenario"],
                seed=int(values["seed"]),
                clock=clock,  # type: ignore[arg-type]
                software_version=values["software_version"],
                period_s=float(values["period_s"]),
                duration_s=float(values["duration_s"]),
                group_size=int(values["group_size"]),
                vehicles=int(values["vehicles"]),
                policy=values["policy"],
                run_id=values["run_id"],
            )
        except KeyError as exc:
            raise RunFactsError(f"the run record has no {exc.args[0]!r}") from None
        except ValueError as exc:
            raise RunFactsError(f"the run record does not parse: {exc}") from None
