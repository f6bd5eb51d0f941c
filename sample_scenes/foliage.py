"""A user scene: alpha cut-out leaves on branches over textured ground, under a sun and a sky.

A trunk and two branches (tapered tubes, constant "Bark") carry LEAF_COUNT leaves: each leaf is
one quad whose "Leaf" material takes Base Color from a leaf image and Principled Alpha from the
same image's alpha (1 on the leaf, 0 around it), so only the leaf's shape is seen and casts a
shadow. The ground (40 m square) has a grass-and-soil image on Base Color. A sun light 50 degrees
high and a constant sky-blue world light it. Textures are generated with numpy and packed.

Cycles' transparent bounces are raised to 64 (from 8): a shadow ray may cross many cut-outs.

Run as a script to write a .blend:
    python sample_scenes/foliage.py OUT.blend
    blender -b --python sample_scenes/foliage.py -- OUT.blend
"""
import os
import sys

import numpy as np

try:
    if not __package__:
        raise ImportError
    from . import common, shapes, sphere_flake, textures
except ImportError:
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from sample_scenes import common, shapes, sphere_flake, textures

import bpy

LEAF_COUNT = 320
LEAF_LENGTH = 0.2  # metres, stem to tip
LEAF_WIDTH = 0.16  # metres, the quad's width (the blade fills about 80 % of it)
# (start, direction, length, base radius) of the trunk and the branches
BRANCHES = [((0.0, 0.0, 0.0), (0.05, 0.0, 1.0), 1.3, 0.07),
            ((0.05, 0.0, 0.95), (0.8, 0.25, 0.6), 1.2, 0.04),
            ((0.06, 0.0, 1.2), (-0.55, -0.35, 0.75), 1.0, 0.035)]
LEAFY = (1, 2)  # the branches that carry leaves (and the trunk's top)
SKY = (0.32, 0.48, 0.78)
SKY_STRENGTH = 1.0
SUN_STRENGTH = 3.0  # W/m^2 (irradiance facing the sun)
SUN_DIRECTION = (-0.45, 0.45, -0.77)  # where the light travels: down, from +x -y
CAMERA_EYE = (1.9, -2.5, 1.35)
CAMERA_TARGET = (0.1, 0.0, 1.0)
CAMERA_FOV_DEG = 55.0


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _branch(start, direction, length, radius):
    """A tapered tube from start along direction, closed at its tip."""
    profile = [(radius, 0.0), (radius * 0.35, length * 0.97), (0.0, length)]
    tube = shapes.revolve(profile, 12)
    rot = sphere_flake.rotations_z_to(_unit(np.asarray(direction, dtype=np.float64)))[0]
    return shapes.transformed(tube, rot, start)


def _leaves(count, seed=9):
    """``count`` leaf quads along the leafy branches: stem corners at the branch, random turns."""
    rng = np.random.default_rng(seed)
    branch = rng.choice(len(LEAFY) + 1, size=count, p=[0.42, 0.38, 0.2])
    starts = np.array([BRANCHES[b][0] for b in LEAFY] + [BRANCHES[0][0]], dtype=np.float64)
    dirs = _unit(np.array([BRANCHES[b][1] for b in LEAFY] + [BRANCHES[0][1]], dtype=np.float64))
    lengths = np.array([BRANCHES[b][2] for b in LEAFY] + [BRANCHES[0][2]])
    t = np.where(branch < len(LEAFY), rng.uniform(0.3, 0.98, count), rng.uniform(0.75, 0.98, count))
    base = starts[branch] + dirs[branch] * (lengths[branch] * t)[:, None]
    axis = _unit(0.6 * dirs[branch] + rng.normal(size=(count, 3)) + (0.0, 0.0, 0.3))
    side = _unit(np.cross(axis, rng.normal(size=(count, 3))))
    half = 0.5 * LEAF_WIDTH * side
    tip = LEAF_LENGTH * axis
    corners = np.stack([base - half, base + half, base + half + tip, base - half + tip], axis=1)
    faces = np.arange(4 * count, dtype=np.int32).reshape(count, 4)
    uv = np.tile([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)], (count, 1))
    return shapes.Shape(corners.reshape(-1, 3), faces, uv)


def _leaf_material():
    mat = common.principled("Leaf", (0.08, 0.2, 0.03), roughness=0.5, specular_ior_level=0.5)
    bsdf = common.bsdf_of(mat)
    leaf = common.image_node(mat, common.packed_image("Leaf", textures.leaf()), to=bsdf.inputs["Base Color"])
    mat.node_tree.links.new(leaf.outputs["Alpha"], bsdf.inputs["Alpha"])
    return mat


def _ground_material():
    mat = common.principled("Ground", (0.09, 0.11, 0.04), roughness=0.9, specular_ior_level=0.3)
    common.image_node(mat, common.packed_image("Grass and Soil", textures.ground()),
                      to=common.bsdf_of(mat).inputs["Base Color"])
    return mat


def build(resolution=(512, 512), leaves=LEAF_COUNT):
    """Build the scene (the file is reset first) and return it."""
    scene = common.reset()
    common.set_render_settings(scene, resolution=resolution)
    scene.cycles.transparent_max_bounces = 64
    ground = shapes.panel([(-20.0, -20.0, 0.0), (20.0, -20.0, 0.0), (20.0, 20.0, 0.0), (-20.0, 20.0, 0.0)],
                          (0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), metres_per_tile=2.0)
    common.shape_object("Ground", ground, _ground_material())
    bark = common.principled("Bark", (0.1, 0.065, 0.04), roughness=0.8, specular_ior_level=0.3)
    common.shape_object("Branches", shapes.merge(*[_branch(*b) for b in BRANCHES]), bark, smooth=True)
    common.shape_object("Leaves", _leaves(int(leaves)), _leaf_material())
    common.set_world_color(scene, SKY, SKY_STRENGTH)

    sun = bpy.data.lights.new("Sun", "SUN")
    sun.energy = SUN_STRENGTH
    sun.angle = np.radians(1.0)
    sun_obj = bpy.data.objects.new("Sun", sun)
    scene.collection.objects.link(sun_obj)
    sun_obj.matrix_world = common.look_at_matrix((0.0, 0.0, 5.0), np.add((0.0, 0.0, 5.0), SUN_DIRECTION))

    common.camera("Camera", CAMERA_EYE, CAMERA_TARGET, fov_deg=CAMERA_FOV_DEG)
    scene["ilv_scene_name"] = "foliage"
    return scene


def _add_arguments(parser):
    parser.add_argument("--leaves", type=int, default=None, help=f"number of leaves (default {LEAF_COUNT})")
    return ["leaves"]


if __name__ == "__main__":
    common.main(build, description=__doc__, add_arguments=_add_arguments)
