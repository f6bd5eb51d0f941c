"""Stress scene crevice: a tight corner and a narrow crevice, lit at a slant.

Irradiance changes fast where two surfaces nearly meet: an irradiance cache's records there are
small (d_avg is a few centimetres) and the ones just outside are large, so interpolation shows
blotches and dark or bright seams along the gap (Krivanek et al. 2006 clamp the radii of
neighbours for this). Two such places: a block 1.5 cm in front of the back wall (the wall behind
it and the floor at its foot go dark within centimetres) and a wedge-shaped crevice, a plate
standing at 15 degrees to the right wall, 1 cm from it at the back and 0.5 m from it at the front.

Layout (metres, Z up): a closed room x in [-2.5, 2.5], y in [-2, 2], z in [0, 2.5]. Block x in
[-0.9, 0.1], y in [1.385, 1.985], z in [0, 1.0]. Plate 2 cm thick, 2 m long, 1.6 m high, from
(2.49, 1.99) to about (1.97, 0.06) in plan. The only light: a 300 W spot light (radius 0.05 m,
cone 80 degrees) at (2.2, -1.7, 2.3), high in the right front corner, aimed at (0.3, 1.8, 0.4): it
grazes the back wall and shines into the crevice's mouth, along the right wall. The camera stands at
(1.7, -1.8, 1.5), inside the crevice's wedge extended, looking at the block and into the crevice;
the orbit (20 degrees about the room centre) keeps it in the room. Mean radiance of the Cycles
image about 0.44 (Standard view).

Run as a script to write a .blend:
    python sample_scenes/stress/crevice.py OUT.blend
    python -m ilv_engine render stress_crevice --method ilv --resolution 128 128 --out X.exr
"""
import math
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
from mathutils import Vector

ROOM_LO, ROOM_HI = (-2.5, -2.0, 0.0), (2.5, 2.0, 2.5)
BLOCK_GAP = 0.015  # metres between the block's back and the back wall (y = 2)
BLOCK_LO, BLOCK_HI = (-0.9, 2.0 - BLOCK_GAP - 0.6, 0.0), (0.1, 2.0 - BLOCK_GAP, 1.0)
PLATE_APEX = (2.49, 1.99)   # plan position of the plate's back corner, 1 cm from the right wall
PLATE_ANGLE_DEG = 15.0      # between the plate and the right wall
PLATE_LENGTH, PLATE_HEIGHT, PLATE_THICKNESS = 2.0, 1.6, 0.02
SPOT_POSITION, SPOT_TARGET = (2.2, -1.7, 2.3), (0.3, 1.8, 0.4)
SPOT_POWER = 300.0  # watts
SPOT_RADIUS, SPOT_SIZE_DEG, SPOT_BLEND = 0.05, 80.0, 0.3
CAMERA_EYE, CAMERA_TARGET, CAMERA_FOV_DEG = (1.7, -1.8, 1.5), (1.3, 1.6, 0.6), 65.0

WHITE = (0.8, 0.8, 0.8)
BLOCK = (0.75, 0.55, 0.35)
PLATE = (0.45, 0.6, 0.75)


def plate():
    """The plate: a 2 cm slab standing on the floor, its back face toward the right wall, turned
    PLATE_ANGLE_DEG away from it about its back corner (the crevice's apex)."""
    a = math.radians(PLATE_ANGLE_DEG)
    # local frame: x across the slab (the back face at x = 0 faces +x, the wall), y along it
    # toward the room's front, z up; turned about z so y runs away from the wall at angle a
    slab = shapes.box((-PLATE_THICKNESS, -PLATE_LENGTH, 0.0), (0.0, 0.0, PLATE_HEIGHT))
    turn = np.array([[math.cos(a), math.sin(a), 0.0], [-math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    return shapes.transformed(slab, turn, (PLATE_APEX[0], PLATE_APEX[1], 0.0))


def build(resolution=(512, 512), light_power=None):
    """Build the scene (the file is reset first) and return it."""
    scene = common.reset()
    common.set_render_settings(scene, resolution=resolution)
    white = common.diffuse("White", WHITE)
    for name, shape in parts.room_panels(ROOM_LO, ROOM_HI).items():
        common.shape_object(name, shape, white)
    common.shape_object("Block", shapes.box(BLOCK_LO, BLOCK_HI), common.diffuse("Block", BLOCK))
    common.shape_object("Plate", plate(), common.diffuse("Plate", PLATE))

    light = bpy.data.lights.new("Spot", "SPOT")
    light.energy = float(SPOT_POWER if light_power is None else light_power)
    light.shadow_soft_size = SPOT_RADIUS
    light.spot_size = math.radians(SPOT_SIZE_DEG)
    light.spot_blend = SPOT_BLEND
    light_obj = bpy.data.objects.new("Spot", light)
    scene.collection.objects.link(light_obj)
    light_obj.location = SPOT_POSITION
    aim = Vector(SPOT_TARGET) - Vector(SPOT_POSITION)
    light_obj.rotation_euler = aim.to_track_quat("-Z", "Y").to_euler()  # a spot shines down its -Z

    common.camera("Camera", CAMERA_EYE, CAMERA_TARGET, fov_deg=CAMERA_FOV_DEG)
    scene["ilv_scene_name"] = "stress_crevice"
    return scene


if __name__ == "__main__":
    common.main(build, description=__doc__)
