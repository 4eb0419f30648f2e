"""The identified multirotor model (batched) and the per-vehicle MAVLink process.

Rooms, bottom first (``tests/test_layers.py`` holds them to this order):

- ``dynamics``: the identified model (channels, plant, controllers, compiled steps, tuning);
- ``mavlink``: the transport (links, streams, endpoints, the codec, signing);
- ``autopilot``: the emulated firmware on top of both (flight modes, parameters, commands,
  setpoints, telemetry, missions, fence, failsafes, FTP);
- ``firmware_physics``: real firmware flying the model (ArduPilot's JSON physics, its mixer).

The vehicle process itself (``python -m vehicles``: ``vehicle``, ``node``, ``cli``, ``config``)
sits on the floor, above its rooms. Nothing is imported eagerly, so that ``python -m vehicles``
can configure the process (one BLAS thread) before numpy loads.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vehicles.dynamics.model import Multirotor
    from vehicles.dynamics.model_params import VehicleParams

__all__ = ["Multirotor", "VehicleParams"]


def __getattr__(name: str) -> Any:
    if name == "Multirotor":
        from vehicles.dynamics.model import Multirotor

        return Multirotor
    if name == "VehicleParams":
        from vehicles.dynamics.model_params import VehicleParams

        return VehicleParams
    raise AttributeError(f"module 'vehicles' has no attribute {name!r}")
