"""Stress scene "sun_window" (issue 16): sunlight through a window into a dark, closed room.

The only light is a SUN light outside; its beam enters through one window opening and makes a bright,
sharp-edged patch on the floor. Everything else in the room is lit indirectly, mostly by that patch:
a bright source that covers a small part of every shading point's hemisphere, with a hard edge that
irradiance-cache records (and their gradients) straddle, and a large dark remainder whose records
see the patch from far away (noise, blotches).

Layout (metres, Z up): a closed room x in [-2, 2], y in [-2.5, 2.5], z in [0, 2.7]; light walls and
ceiling (albedo 0.65), a floor of 0.5. The window: an opening in the wall x = 2, y in [-0.6, 0.6],
z in [1.0, 2.0], with a 0.15 m deep reveal (the wall's thickness there). A sofa-like block and a low
table stand in the room. The SUN (strength 25 W/m^2, 0.53 degree disc) shines from 35 degrees above
the horizon, 10 degrees off the window's axis: the patch lies on the floor around (-0.1, -0.4).
World black: the window shows nothing outside. The camera stands near the corner x = -1.5, y = -1.6 at
1.6 m and looks at the window and the patch; the orbit (20 degrees about the room's centre) keeps it
inside. Cycles 128 x 128, 256 spp: mean radiance about 0.25 (Standard view; the patch about 2.3,
the rest of the room mostly below 0.1).

Run as a script to write a .blend:
    python sample_scenes/stress/sun_window.py OUT.blend
    blender -b --python sample_scenes/stress/sun_window.py -- OUT.blend
"""
import math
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

ROOM_MIN = (-2.0, -2.5, 0.0)
ROOM_MAX = (2.0, 2.5, 2.7)
WINDOW = {"y": (-0.6, 0.6), "z": (1.0, 2.0), "depth": 0.15}  # in the wall x = ROOM_MAX[0]
SUN_STRENGTH = 25.0  # W/m^2 on a surface facing the sun
SUN_ELEVATION_DEG = 35.0
SUN_AZIMUTH_DEG = 10.0  # from the window's axis (+x), counter-clockwise seen from +Z
SUN_ANGLE_DEG = 0.53
CAMERA_EYE = (-1.5, -1.6, 1.6)
CAMERA_TARGET = (1.0, 0.2, 0.7)
CAMERA_FOV_DEG = 70.0

Y_AXIS, Z_AXIS, X_AXIS = (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0)


def window_wall():
    """The wall x = ROOM_MAX[0] around the opening (four panels) and the opening's reveal (four sides)."""
    (_, y0, z0), (x1, y1, z1) = ROOM_MIN, ROOM_MAX
    (wy0, wy1), (wz0, wz1), depth = WINDOW["y"], WINDOW["z"], WINDOW["depth"]
    inside = (0.0, 0.0, 0.5 * (z0 + z1))
    rects = [((y0, z0), (y1, wz0)), ((y0, wz1), (y1, z1)), ((y0, wz0), (wy0, wz1)), ((wy1, wz0), (y1, wz1))]
    pieces = [shapes.panel([(x1, a, b), (x1, c, b), (x1, c, d), (x1, a, d)], inside, Y_AXIS, Z_AXIS)
              for (a, b), (c, d) in rects]
    xo = x1 + depth
    axis = (x1, 0.5 * (wy0 + wy1), 0.5 * (wz0 + wz1))  # the reveal's sides face the opening's axis
    for z in (wz0, wz1):
        pieces.append(shapes.panel([(x1, wy0, z), (xo, wy0, z), (xo, wy1, z), (x1, wy1, z)], axis, X_AXIS, Y_AXIS))
    for y in (wy0, wy1):
        pieces.append(shapes.panel([(x1, y, wz0), (xo, y, wz0), (xo, y, wz1), (x1, y, wz1)], axis, X_AXIS, Z_AXIS))
    return shapes.merge(*pieces)


def sun_direction():
    """Unit vector from the room toward the sun."""
    e, a = math.radians(SUN_ELEVATION_DEG), math.radians(SUN_AZIMUTH_DEG)
    return np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])


def build(resolution=(512, 512), light_power=None):
    """Build the scene (the file is reset first) and return it."""
    scene = common.reset()
    common.set_render_settings(scene, resolution=resolution)  # world black
    panels = parts.room_panels(ROOM_MIN, ROOM_MAX)
    walls = common.diffuse("Walls", (0.65, 0.64, 0.62))
    common.shape_object("Walls", shapes.merge(*(panels[k] for k in ("Wall -X", "Wall -Y", "Wall +Y", "Ceiling"))),
                        walls)
    common.shape_object("Window Wall", window_wall(), walls)
    common.shape_object("Floor", panels["Floor"], common.diffuse("Floor", (0.5, 0.45, 0.4)))
    common.shape_object("Sofa", shapes.merge(shapes.box((-1.9, -0.4, 0.0), (-1.1, 1.6, 0.45)),
                                             shapes.box((-1.9, -0.4, 0.45), (-1.7, 1.6, 0.9))),
                        common.diffuse("Sofa", (0.2, 0.35, 0.5)))
    common.shape_object("Low Table", fast_orbit.table((-0.9, 0.5), (-0.1, 1.3, 0.45)),
                        common.diffuse("Wood", (0.45, 0.28, 0.14)))

    x1 = ROOM_MAX[0]
    (wy0, wy1), (wz0, wz1) = WINDOW["y"], WINDOW["z"]
    through = np.array([x1, 0.5 * (wy0 + wy1), 0.5 * (wz0 + wz1)])  # the window's centre
    d = sun_direction()
    patch = through - d * (through[2] / d[2])  # where the beam through the centre meets the floor
    sun = fast_orbit.light(scene, "Sun", "SUN", SUN_STRENGTH if light_power is None else light_power,
                           tuple(patch + 10.0 * d), tuple(patch))
    sun.data.angle = math.radians(SUN_ANGLE_DEG)
    common.camera("Camera", CAMERA_EYE, CAMERA_TARGET, fov_deg=CAMERA_FOV_DEG)
    scene["ilv_scene_name"] = "stress_sun_window"
    return scene


if __name__ == "__main__":
    common.main(build, description=__doc__)
