"""The identified multirotor model (batched) and the per-vehicle MAVLink process.

Nothing is imported eagerly, so that ``python -m vehicles`` can configure the process (one BLAS
thread) before numpy loads.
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
