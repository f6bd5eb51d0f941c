"""Scene A of the paper (section 5): Cornell Box 1.

The Cornell box from Cornell's measured data (open front, as the original),
two diffuse blocks and a spherical light source instead of the ceiling quad.
Cornell coordinates (x, y, z) in millimetres map to Blender's Z-up metres by
(x, y, z) -> (-x, z, y) * 0.01, a proper rotation (determinant +1) with a
factor, so the red wall (Cornell x = 552.8) is on the left of the image and the
box is 5.5 m wide.

Run as a script to write a .blend:
    python sample_scenes/cornell_box_1.py OUT.blend
    blender -b --python sample_scenes/cornell_box_1.py -- OUT.blend
"""
import os
import sys

import numpy as np

try:
    if not __package__:
        raise ImportError
    from . import common
except ImportError:
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from sample_scenes import common

import bpy

SCALE = 0.01  # Cornell millimetres -> Blender units (centimetres of the data become metres / 100)

WHITE = (0.725, 0.71, 0.68)
RED = (0.63, 0.065, 0.05)
GREEN = (0.14, 0.45, 0.091)

# Cornell's measured data (mm, Y up, camera looking +z).
FLOOR = [(552.8, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 559.2), (549.6, 0.0, 559.2)]
CEILING = [(556.0, 548.8, 0.0), (556.0, 548.8, 559.2), (0.0, 548.8, 559.2), (0.0, 548.8, 0.0)]
BACK_WALL = [(549.6, 0.0, 559.2), (0.0, 0.0, 559.2), (0.0, 548.8, 559.2), (556.0, 548.8, 559.2)]
RIGHT_WALL = [(0.0, 0.0, 559.2), (0.0, 0.0, 0.0), (0.0, 548.8, 0.0), (0.0, 548.8, 559.2)]  # green
LEFT_WALL = [(552.8, 0.0, 0.0), (549.6, 0.0, 559.2), (556.0, 548.8, 559.2), (556.0, 548.8, 0.0)]  # red
SHORT_BLOCK_TOP = [(130.0, 165.0, 65.0), (82.0, 165.0, 225.0), (240.0, 165.0, 272.0), (290.0, 165.0, 114.0)]
TALL_BLOCK_TOP = [(423.0, 330.0, 247.0), (265.0, 330.0, 296.0), (314.0, 330.0, 456.0), (472.0, 330.0, 406.0)]
ROOM_CENTRE = (278.0, 274.4, 279.6)

CAMERA_EYE = (278.0, 273.0, -800.0)
CAMERA_DIR = (0.0, 0.0, 1.0)
CAMERA_UP = (0.0, 1.0, 0.0)
CAMERA_FOV_DEG = 39.3

# The spherical light: centred under the ceiling's centre, 0.5 m below it.
LIGHT_CENTRE = (278.0, 548.8 - 50.0, 279.6)
LIGHT_RADIUS = 0.4  # metres (Blender units)
LIGHT_POWER = 230.0  # watts: mean linear radiance of the image about 0.31 (Cycles)


def to_blender(p, scale=SCALE):
    """Cornell (x, y, z) mm -> Blender Z-up: (-x, z, y) * scale."""
    p = np.asarray(p, dtype=np.float64)
    return np.stack([-p[..., 0], p[..., 2], p[..., 1]], axis=-1) * scale


def _oriented_triangles(verts, quads, inside_point=None, outside_point=None):
    """Split quads (4 indices into verts each) into two triangles each, wound
    so their normals point toward inside_point (room walls) or away from
    outside_point (closed solids). Returns an (2 * len(quads), 3) int array."""
    verts = np.asarray(verts, dtype=np.float64)
    tris = []
    for quad in quads:
        quad = list(quad)
        q = verts[quad]
        centre = q.mean(axis=0)
        normal = np.cross(q[1] - q[0], q[2] - q[0]) + np.cross(q[2] - q[0], q[3] - q[0])
        if inside_point is not None:
            flip = np.dot(normal, np.asarray(inside_point) - centre) < 0
        else:
            flip = np.dot(normal, centre - np.asarray(outside_point)) < 0
        if flip:
            quad = quad[::-1]
        tris.append((quad[0], quad[1], quad[2]))
        tris.append((quad[0], quad[2], quad[3]))
    return np.array(tris, dtype=np.int32)


def _room_object(name, quad, material):
    tris = _oriented_triangles(quad, [(0, 1, 2, 3)], inside_point=ROOM_CENTRE)
    return common.mesh_object(name, to_blender(quad), tris, material)


def _block_object(name, top, material):
    """A block of 5 faces (top and sides, 10 triangles) from its 4 top corners down to
    the floor (y = 0), faces pointing outward. Like Cornell's data it has no bottom face:
    a bottom coplanar with the floor would make the floor under the glass block ambiguous
    (two coincident surfaces); here the floor closes the block."""
    top = np.asarray(top, dtype=np.float64)
    bottom = top * (1.0, 0.0, 1.0)
    verts = np.concatenate([top, bottom])  # 0-3 top, 4-7 bottom
    quads = [(0, 1, 2, 3)] + [(i, (i + 1) % 4, 4 + (i + 1) % 4, 4 + i) for i in range(4)]
    inner = top.mean(axis=0)
    inner[1] *= 0.5  # the block's centre: half way down to the floor
    tris = _oriented_triangles(verts, quads, outside_point=inner)
    return common.mesh_object(name, to_blender(verts), tris, material)


def build(resolution=(512, 512), tall_block_glass=False, light_power=None):
    """Build the scene (the file is reset first) and return it.

    tall_block_glass=True gives Cornell Box 2 (scene B)."""
    scene = common.reset()
    common.set_render_settings(scene, resolution=resolution)

    white = common.diffuse("White", WHITE)
    red = common.diffuse("Red", RED)
    green = common.diffuse("Green", GREEN)

    _room_object("Floor", FLOOR, white)
    _room_object("Ceiling", CEILING, white)
    _room_object("Back Wall", BACK_WALL, white)
    _room_object("Left Wall", LEFT_WALL, red)
    _room_object("Right Wall", RIGHT_WALL, green)
    _block_object("Short Block", SHORT_BLOCK_TOP, white)
    tall_material = common.glass("Glass") if tall_block_glass else white
    _block_object("Tall Block", TALL_BLOCK_TOP, tall_material)

    light = bpy.data.lights.new("Sphere Light", "POINT")
    light.energy = float(LIGHT_POWER if light_power is None else light_power)
    light.shadow_soft_size = LIGHT_RADIUS
    light.color = (1.0, 1.0, 1.0)
    if hasattr(light, "use_soft_falloff"):
        light.use_soft_falloff = False  # a plain sphere light (Blender >= 4.0 option)
    light_obj = bpy.data.objects.new("Sphere Light", light)
    scene.collection.objects.link(light_obj)
    light_obj.location = tuple(to_blender(LIGHT_CENTRE))

    eye = to_blender(CAMERA_EYE)
    target = eye + to_blender(CAMERA_DIR, scale=1.0)
    common.camera("Camera", tuple(eye), tuple(target), tuple(to_blender(CAMERA_UP, scale=1.0)),
                  CAMERA_FOV_DEG)
    scene["ilv_scene_name"] = "cornell_box_2" if tall_block_glass else "cornell_box_1"
    return scene


if __name__ == "__main__":
    common.main(build, description=__doc__)
