"""Stress scene "zoom" (issue 16): a 2x zoom in 10 frames onto fine detail on the far wall.

The focal length grows while the eye stays, so the image magnifies about its centre: the render
cache's points spread apart (each covers more pixels every frame, and gaps open between them), and the
ILV records, spaced in screen pixels for the first frame, become too coarse for the magnified detail
(the shadows and the dark gaps between the small boxes).

Layout (metres, Z up): a closed room x in [-2, 2], y in [-3, 3], z in [0, 2.8]; grey walls (albedo 0.6),
floor and ceiling. On the far wall (y = 3) a grid of 14 x 9 small boxes (10 cm square, 6 cm deep,
18 cm apart, in three colours) between z = 0.5 and 2.1 m. A square area light (0.6 m, 35 W) near the
ceiling 1.2 m in front of the far wall, tilted to graze the wall, so every box casts a shadow on it.
The camera stands near the near wall (y = -2.7, 1.4 m high) looking at the far wall's centre, 55 degrees
across: the first frame shows the whole wall, the last (2x) the box grid only. Cycles 128 x 128,
256 spp: mean radiance about 0.18 (Standard view).

Run as a script to write a .blend:
    python sample_scenes/stress/zoom.py OUT.blend
    blender -b --python sample_scenes/stress/zoom.py -- OUT.blend
"""
import os
import sys

import numpy as np

try:
    if not __package__:
        raise ImportError
    from .. import common, shapes
    from . import fast_orbit, parts
except ImportError:
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    from sample_scenes import common, shapes
    from sample_scenes.stress import fast_orbit, parts

ROOM_MIN = (-2.0, -3.0, 0.0)
ROOM_MAX = (2.0, 3.0, 2.8)
GRID = {"columns": 14, "rows": 9, "size": 0.10, "depth": 0.06, "pitch": 0.18, "bottom": 0.5}
COLOURS = ((0.75, 0.2, 0.1), (0.15, 0.5, 0.7), (0.85, 0.8, 0.3))
LIGHT_POWER = 35.0  # watts, a 0.6 m square area light grazing the far wall
CAMERA_EYE = (0.0, -2.7, 1.4)
CAMERA_TARGET = (0.0, 3.0, 1.3)
CAMERA_FOV_DEG = 55.0


def box_grid():
    """The far wall's boxes, one shape per colour (the colours alternate along rows and columns)."""
    g, wall = GRID, ROOM_MAX[1]
    x0 = -0.5 * (g["columns"] - 1) * g["pitch"]
    groups = [[] for _ in COLOURS]
    for i, j in np.ndindex(g["rows"], g["columns"]):
        x, z = x0 + j * g["pitch"], g["bottom"] + i * g["pitch"]
        half = 0.5 * g["size"]
        groups[(i + j) % len(COLOURS)].append(
            shapes.box((x - half, wall - g["depth"], z), (x + half, wall, z + g["size"])))
    return [shapes.merge(*boxes) for boxes in groups]


def build(resolution=(512, 512), light_power=None):
    """Build the scene (the file is reset first) and return it."""
    scene = common.reset()
    common.set_render_settings(scene, resolution=resolution)
    walls = common.diffuse("Walls", (0.6, 0.6, 0.58))
    panels = parts.room_panels(ROOM_MIN, ROOM_MAX)
    common.shape_object("Room", shapes.merge(*panels.values()), walls)
    for k, (shape, colour) in enumerate(zip(box_grid(), COLOURS)):
        common.shape_object(f"Wall Boxes {k + 1}", shape, common.diffuse(f"Wall Boxes {k + 1}", colour))
    fast_orbit.area_light(scene, "Area Light", LIGHT_POWER if light_power is None else light_power,
                          (0.0, ROOM_MAX[1] - 1.2, ROOM_MAX[2] - 0.1), (0.0, ROOM_MAX[1], 1.0), size=0.6)
    common.camera("Camera", CAMERA_EYE, CAMERA_TARGET, fov_deg=CAMERA_FOV_DEG)
    scene["ilv_scene_name"] = "stress_zoom"
    return scene


if __name__ == "__main__":
    common.main(build, description=__doc__)
