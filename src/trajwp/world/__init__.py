"""The procedural world: apartments and two-storey homes built from rooms, furniture and clutter, for
dataset generation (the simulator, :mod:`trajwp.sim`, loads and renders them; it imports nothing
from here)."""

from trajwp.world.procedural import ApartmentConfig, generate_apartment
from trajwp.world.two_storey import StairConfig, generate_two_storey

__all__ = ["ApartmentConfig", "StairConfig", "generate_apartment", "generate_two_storey"]
