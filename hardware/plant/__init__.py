"""The simulated catheter plant: a quasi-static elastica rod under pneumatic actuation.

Only :mod:`hardware.bench` builds it; everything above talks to the session.
"""

from hardware.plant.config import PlantConfig, load_plant_config, parse_plant_config
from hardware.plant.plant import PlantInputError, SimulatedPlant
from hardware.plant.rod import RodSolveError

__all__ = [
    "PlantConfig",
    "PlantInputError",
    "RodSolveError",
    "SimulatedPlant",
    "load_plant_config",
    "parse_plant_config",
]
