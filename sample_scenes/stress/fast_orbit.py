"""Stress scene "fast_orbit" (issue 16): fast camera motion, 90 degrees about the room's centre in 10 frames.

Between two frames the view turns 10 degrees, so few of the render cache's points reproject onto the
new frame and most pixels show new surfaces: the cache has to fill them from few samples (noise,
smears) and the ILV records made for the last frame cover little of the new one.

Layout (metres, Z up): a closed room x, y in [-2.5, 2.5], z in [0, 2.8] with coloured walls
(x = -2.5 red, x = 2.5 green, y = 2.5 blue, y = -2.5 yellow; floor and ceiling white), furnished
with a table (top 0.75 m high), a cabinet against the blue wall, a tall shelf against the green wall
and three boxes on the floor. One square area light (1 m, 100 W) under the ceiling's centre.
The camera stands 0.9 m from the room's centre, 1.5 m high, looking across the room; the orbit turns
it about the vertical axis through the room's centre (the bounding box's), so across the 90 degrees
it stays inside the room and looks at furniture and walls all the way. Cycles 128 x 128, 256 spp:
mean radiance about 0.27 (Standard view).

Run as a script to write a .blend:
    python sample_scenes/stress/fast_orbit.py OUT.blend
    blender -b --python sample_scenes/stress/fast_orbit.py -- OUT.blend
"""
import os
import sys

import numpy as np

try:
    if not __package__:
        raise ImportError
    from .. import common, shapes
    from . import parts
except ImportError:
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    from sample_scenes import common, shapes
    from sample_scenes.stress import parts

import bpy

ROOM_MIN = (-2.5, -2.5, 0.0)
ROOM_MAX = (2.5, 2.5, 2.8)
LIGHT_POWER = 100.0  # watts, a 1 m square area light just under the ceiling
CAMERA_EYE = (0.55, -0.7, 1.5)
CAMERA_TARGET = (-1.2, 2.2, 0.9)
CAMERA_FOV_DEG = 70.0


def light(scene, name, kind, power, location, look_at):
    """A bpy light of ``kind`` (POINT, SPOT, SUN, AREA) and ``power`` (watts; W/m^2 for a sun) at
    location, emitting toward look_at (a light shines along its -Z). Returns the object."""
    data = bpy.data.lights.new(name, kind)
    data.energy = float(power)
    obj = bpy.data.objects.new(name, data)
    scene.collection.objects.link(obj)
    forward = np.asarray(look_at, np.float64) - np.asarray(location, np.float64)
    up = (0.0, 1.0, 0.0) if abs(forward[2]) > 0.9 * np.linalg.norm(forward) else (0.0, 0.0, 1.0)
    obj.matrix_world = common.look_at_matrix(location, look_at, up_axis=up)
    return obj


def area_light(scene, name, power, location, look_at, size=1.0):
    """A square area light of ``size`` metres and ``power`` watts at location, emitting toward look_at."""
    obj = light(scene, name, "AREA", power, location, look_at)
    obj.data.shape = "SQUARE"
    obj.data.size = float(size)
    return obj


def table(lo, hi, top=0.04, leg=0.06):
    """A table over the floor rectangle lo..hi ((x, y) corners) hi[2] metres high: a top slab and four legs."""
    (x0, y0), (x1, y1, h) = lo, hi
    legs = [shapes.box((x, y, 0.0), (x + leg, y + leg, h - top))
            for x in (x0 + 0.05, x1 - 0.05 - leg) for y in (y0 + 0.05, y1 - 0.05 - leg)]
    return shapes.merge(shapes.box((x0, y0, h - top), (x1, y1, h)), *legs)


def build(resolution=(512, 512), light_power=None):
    """Build the scene (the file is reset first) and return it."""
    scene = common.reset()
    common.set_render_settings(scene, resolution=resolution)
    colours = {"Floor": (0.7, 0.7, 0.68), "Ceiling": (0.75, 0.75, 0.75), "Wall -X": (0.65, 0.1, 0.08),
               "Wall +X": (0.15, 0.5, 0.12), "Wall +Y": (0.15, 0.25, 0.6), "Wall -Y": (0.7, 0.6, 0.2)}
    for face, panel in parts.room_panels(ROOM_MIN, ROOM_MAX).items():
        common.shape_object(face, panel, common.diffuse(face, colours[face]))

    wood = common.diffuse("Wood", (0.45, 0.28, 0.14))
    common.shape_object("Table", table((-0.9, 0.4), (0.5, 1.3, 0.75)), wood)
    common.shape_object("Cabinet", shapes.box((-1.8, 2.0, 0.0), (-0.4, 2.5, 1.0)),
                        common.diffuse("Cabinet", (0.6, 0.6, 0.58)))
    shelf = shapes.merge(shapes.box((2.1, -1.2, 0.0), (2.5, 0.2, 0.04)), shapes.box((2.1, -1.2, 1.96), (2.5, 0.2, 2.0)),
                         shapes.box((2.1, -1.2, 0.0), (2.5, -1.16, 2.0)), shapes.box((2.1, 0.16, 0.0), (2.5, 0.2, 2.0)),
                         *[shapes.box((2.1, -1.16, z), (2.5, 0.16, z + 0.03)) for z in (0.5, 1.0, 1.5)])
    common.shape_object("Shelf", shelf, wood)
    boxes = [((-1.9, -1.0, 0.0), (-1.3, -0.4, 0.6), (0.75, 0.72, 0.7)),
             ((-1.2, -1.9, 0.0), (-0.8, -1.5, 0.4), (0.2, 0.45, 0.55)),
             ((1.0, 1.4, 0.0), (1.6, 2.0, 0.35), (0.6, 0.3, 0.45))]
    for i, (lo, hi, colour) in enumerate(boxes):
        common.shape_object(f"Box {i + 1}", shapes.box(lo, hi), common.diffuse(f"Box {i + 1}", colour))

    area_light(scene, "Area Light", LIGHT_POWER if light_power is None else light_power,
               (0.0, 0.0, ROOM_MAX[2] - 0.02), (0.0, 0.0, 0.0))
    common.camera("Camera", CAMERA_EYE, CAMERA_TARGET, fov_deg=CAMERA_FOV_DEG)
    scene["ilv_scene_name"] = "stress_fast_orbit"
    return scene


if __name__ == "__main__":
    common.main(build, description=__doc__)
