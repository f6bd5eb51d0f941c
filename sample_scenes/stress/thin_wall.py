"""Stress scene thin_wall: light leaking through a 2 cm wall between a lit and an unlit room.

An irradiance cache's records are spheres: a record made on the lit floor next to the wall reaches
through a wall thinner than its radius onto the unlit floor (same normal, 2 cm away), and the unlit
side shows a bright seam along the foot of the wall that Cycles does not have (section 4.2.1's
|AB| < d_avg_B is what stops it).

Layout (metres, Z up): one box x in [-3, 3], y in [-2, 2], z in [0, 2.6], split at x = 0 by a
partition wall 2 cm thick (x in [-0.01, 0.01]) with a doorway y in [-1.3, -0.4], z in [0, 2.0].
The lit room (x > 0) holds the only light: a 60 W point light (radius 0.1 m) 0.4 m from the wall,
at (0.4, 0.6, 0.9). The unlit room (x < 0) gets light only through the doorway. The camera stands
in the unlit room at (-2.4, 0.9, 1.5) looking at the wall, its foot and the doorway (the orbit
turns it about the box centre on the wall, 20 degrees, and keeps it in the unlit room). Mean
radiance of the Cycles image about 0.1 (Standard view).

Run as a script to write a .blend:
    python sample_scenes/stress/thin_wall.py OUT.blend
    python -m ilv_engine render stress_thin_wall --method ilv --resolution 128 128 --out X.exr
"""
import os
import sys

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

ROOM_LO, ROOM_HI = (-3.0, -2.0, 0.0), (3.0, 2.0, 2.6)
WALL_THICKNESS = 0.02  # metres: the partition spans x in [-0.01, 0.01]
DOOR_Y = (-1.3, -0.4)
DOOR_HEIGHT = 2.0
LIGHT_POSITION = (0.4, 0.6, 0.9)  # in the lit room (x > 0), 0.4 m from the wall
LIGHT_POWER = 60.0  # watts
LIGHT_RADIUS = 0.1
CAMERA_EYE, CAMERA_TARGET, CAMERA_FOV_DEG = (-2.4, 0.9, 1.5), (0.0, -0.4, 0.9), 60.0

WHITE = (0.8, 0.8, 0.8)
FLOOR = (0.6, 0.6, 0.6)


def partition():
    """The 2 cm wall with its doorway: three closed boxes (beside the door on either side, above it)."""
    h, top = WALL_THICKNESS / 2.0, ROOM_HI[2]
    return shapes.merge(shapes.box((-h, ROOM_LO[1], 0.0), (h, DOOR_Y[0], top)),
                        shapes.box((-h, DOOR_Y[1], 0.0), (h, ROOM_HI[1], top)),
                        shapes.box((-h, DOOR_Y[0], DOOR_HEIGHT), (h, DOOR_Y[1], top)))


def build(resolution=(512, 512), light_power=None):
    """Build the scene (the file is reset first) and return it."""
    scene = common.reset()
    common.set_render_settings(scene, resolution=resolution)
    white, floor = common.diffuse("White", WHITE), common.diffuse("Floor", FLOOR)
    for name, shape in parts.room_panels(ROOM_LO, ROOM_HI).items():
        common.shape_object(name, shape, floor if name == "Floor" else white)
    common.shape_object("Partition Wall", partition(), white)

    light = bpy.data.lights.new("Lamp", "POINT")
    light.energy = float(LIGHT_POWER if light_power is None else light_power)
    light.shadow_soft_size = LIGHT_RADIUS
    light_obj = bpy.data.objects.new("Lamp", light)
    scene.collection.objects.link(light_obj)
    light_obj.location = LIGHT_POSITION

    common.camera("Camera", CAMERA_EYE, CAMERA_TARGET, fov_deg=CAMERA_FOV_DEG)
    scene["ilv_scene_name"] = "stress_thin_wall"
    return scene


if __name__ == "__main__":
    common.main(build, description=__doc__)
