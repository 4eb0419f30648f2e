"""The identified multirotor model (batched) and the per-vehicle MAVLink process.

Nothing is imported eagerly, so that ``python -m vehicles`` can configure the process (one BLAS
thread) before numpy loads.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vehicles.model import Multirotor
    from vehicles.model_params import VehicleParams

__all__ = ["Multirotor", "VehicleParams"]


def __getattr__(name: str) -> Any:
    if name == "Multirotor":
        from vehicles.model import Multirotor

        return Multirotor
    if name == "VehicleParams":
        from vehicles.model_params import VehicleParams

        return VehicleParams
    raise AttributeError(f"module 'vehicles' has no attribute {name!r}")
