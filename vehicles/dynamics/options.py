"""The disturbances a vehicle flies in, as command-line flags: one option group (``--wind``,
``--gust``, ``--position-noise``, ``--velocity-noise``, ``--seed``) for every process that flies
the identified model: the emulated vehicle (``VehicleOptions``) and ArduPilot's JSON physics
(``JsonBackendConfig``) hold it as a ``nested`` field."""

from __future__ import annotations

import math
from dataclasses import dataclass

from contracts.argv import FLOAT, INT, TRIPLE, ArgvConfig, option
from vehicles.dynamics.model_params import Disturbances


@dataclass(frozen=True)
class DisturbanceOptions(ArgvConfig):
    """Wind and sensor noise, drawn from a seed."""

    PROG = "disturbances"

    wind_ned: tuple[float, float, float] = option("--wind", "mean wind N,E,D in m/s", TRIPLE, default=(0.0, 0.0, 0.0))
    gust_mps: float = option("--gust", "gust standard deviation, m/s", FLOAT, default=0.0)
    position_noise_m: float = option("--position-noise", "position sensor noise, m", FLOAT, default=0.0)
    velocity_noise_mps: float = option("--velocity-noise", "velocity sensor noise, m/s", FLOAT, default=0.0)
    seed: int = option("--seed", "seed of the wind and noise", INT, default=0)

    def __post_init__(self) -> None:
        if not min(self.gust_mps, self.position_noise_m, self.velocity_noise_mps) >= 0:
            raise ValueError("--gust, --position-noise and --velocity-noise must be >= 0")
        if not all(math.isfinite(x) for x in self.wind_ned):
            raise ValueError("--wind must be finite")

    @property
    def disturbances(self) -> Disturbances:
        return Disturbances(
            wind_ned=self.wind_ned,
            gust_std=self.gust_mps,
            position_noise_std=self.position_noise_m,
            velocity_noise_std=self.velocity_noise_mps,
            seed=self.seed,
        )
