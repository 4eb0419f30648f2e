"""The identified multirotor model (batched) and the per-vehicle MAVLink process."""

from vehicles.model import Multirotor
from vehicles.params import VehicleParams

__all__ = ["Multirotor", "VehicleParams"]
