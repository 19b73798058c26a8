"""Light: the asset's punctual lights and the `--lights` file (punctual.py)."""

from .punctual import KINDS, Light, light_from_khr, lights_from_entries, load_lights_file, rotation_to_direction

__all__ = ["KINDS", "Light", "light_from_khr", "lights_from_entries", "load_lights_file", "rotation_to_direction"]
