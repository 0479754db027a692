"""Bundled scenes: the Middlebury Motorcycle pair and the small synthetic demo scene.

- :func:`write_motorcycle_scene` (``ramvsnet sample motorcycle OUT``): two real views with dense GT depth.
- :func:`write_demo_scene` (``ramvsnet sample demo OUT``, used by ``ramvsnet demo``): 9 synthetic views.
"""

from ramvsnet.samples.demo import DEMO_CONFIG, write_demo_scene
from ramvsnet.samples.motorcycle import MOTORCYCLE, load_motorcycle, write_motorcycle_scene

#: ``ramvsnet sample NAME``: name → writer(out, overwrite=...) -> Path.
SAMPLES = {"motorcycle": write_motorcycle_scene, "demo": write_demo_scene}

__all__ = ["DEMO_CONFIG", "MOTORCYCLE", "SAMPLES", "load_motorcycle", "write_demo_scene", "write_motorcycle_scene"]
