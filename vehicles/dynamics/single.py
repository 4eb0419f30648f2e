"""One vehicle of a batch-of-one model, read and driven as one vehicle.

The model is batched (``Multirotor`` of batch ``(1, 1)``, or a ``ModelSlot`` of a shared batch);
the vehicle process thinks of one vehicle. ``Single`` is that process's whole view of its
model: vectors as ``(3,)`` arrays, scalars as Python numbers, so no caller indexes ``[0, 0]``.
"""

from __future__ import annotations

import numpy as np

from vehicles.dynamics.model import Multirotor
from vehicles.dynamics.model_params import VehicleParams
from vehicles.dynamics.shared import ModelSlot

FloatArray = np.ndarray


class Single:
    """One vehicle over ``batch``, a batch-(1, 1) model."""

    def __init__(self, batch: Multirotor | ModelSlot) -> None:
        self.batch = batch

    # ------------------------------------------------------------------ state
    @property
    def position_ned(self) -> FloatArray:
        """(3,) m, true."""
        return self.batch.position_ned[0, 0]

    @property
    def velocity_ned(self) -> FloatArray:
        """(3,) m/s, true."""
        return self.batch.velocity_ned[0, 0]

    @property
    def attitude(self) -> FloatArray:
        """(3,) roll, pitch, yaw, rad."""
        return self.batch.attitude[0, 0]

    @property
    def body_rates(self) -> FloatArray:
        """(3,) roll, pitch, yaw rates in the body frame, rad/s."""
        return self.batch.body_rates[0, 0]

    @property
    def yaw(self) -> float:
        return float(self.batch.yaw[0, 0])

    @property
    def thrust(self) -> float:
        """Collective thrust, in units of the hover thrust."""
        return float(self.batch.thrust[0, 0])

    @property
    def on_ground(self) -> bool:
        return bool(self.batch.on_ground[0, 0])

    @property
    def payload_kg(self) -> float:
        return float(self.batch.payload_kg[0, 0])

    @property
    def mass_ratio(self) -> float:
        """All-up mass over the empty vehicle's."""
        return float(self.batch.plant.mass_ratio.ravel()[0])

    def measured(self) -> dict[str, FloatArray]:
        """What the sensors report (noise added): ``position_ned``, ``velocity_ned``, ``attitude``, each (3,)."""
        return {name: value[0, 0] for name, value in self.batch.measured().items()}

    # ------------------------------------------------------------------ driving
    @property
    def params(self) -> VehicleParams:
        return self.batch.params

    @params.setter
    def params(self, params: VehicleParams) -> None:
        self.batch.params = params

    def set_motors(self, on: bool) -> None:
        self.batch.motors_on[...] = on

    def set_payload(self, payload_kg: float) -> None:
        self.batch.set_payload(payload_kg)

    def step(self, velocity_ned: FloatArray, yaw_rate: float, yaw: float, steps: int) -> None:
        """``steps`` internal steps towards the (3,) velocity reference (m/s), holding the heading
        ``yaw`` (rad), or turning at ``yaw_rate`` (rad/s) where ``yaw`` is NaN."""
        self.batch.step(velocity_ned[None, None], np.array([[yaw_rate]]), np.array([[yaw]]), steps=steps)
