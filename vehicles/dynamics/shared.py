"""Several vehicles of one process stepped as one batch of the model.

A ``SharedModel`` owns one ``Multirotor`` of batch ``(1, K)``; each hosted vehicle gets a
``ModelSlot``, which looks like a batch-``(1, 1)`` Multirotor to the autopilot, the telemetry
and the parameters, and reads and writes its own column of the shared arrays. The host steps
all K at once (``SharedModel.step``): the same elementwise code as a batch of one, so the
results are bit for bit those of K separate models, for a tenth of the cost at K = 25
(docs/benchmarks.md).

What a slot cannot do: change its own gains, limits or model constants (PARAM_SET of those)
while it shares the model with others, and have a mean wind or noise level of its own. Its own
gusts and noise it has (one generator per vehicle, seeded as it would be alone), and a payload
of its own (the plant keeps per-vehicle matrices when masses differ).
"""

from __future__ import annotations

import numpy as np

from vehicles.dynamics.model import Multirotor
from vehicles.dynamics.model_params import VehicleParams

FloatArray = np.ndarray


class SharedParamsError(ValueError):
    """A slot's model parameters cannot change while other vehicles share them."""


class SharedModel:
    """Args:
    params: the vehicles' common parameters (no wind, no noise).
    count: K, the number of vehicles.
    """

    def __init__(self, params: VehicleParams, count: int, seeds: tuple[int, ...] | None = None) -> None:
        self.model = Multirotor(params, batch=(1, count), seeds=seeds)
        self.count = count
        self._outputs: dict[str, FloatArray] = {}
        """The model's outputs for all K, computed once per step (each vehicle reads several)."""

    def output(self, name: str) -> FloatArray:
        """``Multirotor.<name>`` for all K vehicles, as of the last step: read-only (every
        output is a new array, never written after, so a slot's view of it stays as it was)."""
        value = self._outputs.get(name)
        if value is None:
            value = self._outputs[name] = getattr(self.model, name)
            value.flags.writeable = False
        return value

    def slot(self, j: int) -> ModelSlot:
        return ModelSlot(self, j)

    def step(self, references: list, steps: int) -> None:
        """Advance every vehicle ``steps`` internal steps holding its ``Reference``."""
        velocity = np.array([[r.velocity_ned for r in references]])
        yaw_rate = np.array([[r.yaw_rate for r in references]])
        yaw = np.array([[r.yaw for r in references]])
        self.model.step(velocity, yaw_rate, yaw, steps=steps)
        self._outputs.clear()

    def set_payload(self, j: int, payload_kg: float) -> None:
        payload = self.model.payload_kg.copy()
        payload[:, j] = payload_kg
        self.model.set_payload(payload)
        self._outputs.clear()


class _Output:
    """A slot's view of one read-only ``Multirotor`` output (``position_ned``, ...)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, slot: ModelSlot, owner: type | None = None) -> FloatArray:
        return slot._out(self.name)


class ModelSlot:
    """Vehicle ``j`` of a ``SharedModel``, with the Multirotor interface of a batch of one."""

    def __init__(self, shared: SharedModel, j: int) -> None:
        self._shared = shared
        self._m = shared.model
        self._cols = slice(j, j + 1)
        self._j = j

    # the state, as read-only (1, 1, ...) views of the shared outputs of the last step
    position_ned = _Output()
    velocity_ned = _Output()
    attitude = _Output()
    body_rates = _Output()
    yaw = _Output()
    thrust = _Output()
    on_ground = _Output()

    def _out(self, name: str) -> FloatArray:
        return self._shared.output(name)[:, self._cols]

    @property
    def motors_on(self) -> FloatArray:
        """A writable view: ``slot.motors_on[...] = True`` switches this vehicle's motors."""
        return self._m.motors_on[:, self._cols]

    @property
    def payload_kg(self) -> FloatArray:
        return self._m.payload_kg[:, self._cols]

    @property
    def plant(self) -> _PlantSlot:
        return _PlantSlot(self._m.plant.mass_ratio[:, self._cols])

    def measured(self) -> dict[str, FloatArray]:
        true = {"position_ned": self.position_ned, "velocity_ned": self.velocity_ned, "attitude": self.attitude}
        return self._m.add_noise(true, index=self._j)

    # configuration
    def set_payload(self, payload_kg: float) -> None:
        self._shared.set_payload(self._j, float(np.asarray(payload_kg).ravel()[0]))

    @property
    def params(self) -> VehicleParams:
        return self._m.params

    @params.setter
    def params(self, params: VehicleParams) -> None:
        if params == self._m.params:
            return
        if self._shared.count > 1:
            raise SharedParamsError("not settable while vehicles share a process (run with --group 1)")
        self._m.params = params

    def step(self, *args: object, **kwargs: object) -> None:
        raise RuntimeError("a shared model is stepped by its host (SharedModel.step)")


class _PlantSlot:
    def __init__(self, mass_ratio: FloatArray) -> None:
        self.mass_ratio = mass_ratio
