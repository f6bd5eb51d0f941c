"""Scenes C and D of the paper (section 5): Haines' sphereflake ("balls" of
the Standard Procedural Databases) made of glass, in a closed room lit by one
square area light.

Flake: root sphere of radius 0.5 at the origin with axis +Z; each sphere of
radius r has 9 children of radius r/3 centred at parent + R.dir * (4r/3)
(touching it), R being the rotation taking +Z to the parent's axis (here the
smallest such rotation) and a child's axis the unit vector from its parent.
Directions: 6 on the equator at azimuths 15, 75, ..., 315 degrees and 3 at
elevation 54.74 degrees at azimuths 45, 165, 285. Level n has sum(9^k, k=0..n)
spheres: 10, 91, 820, 7381, 66430.

All spheres are one smooth-shaded triangle mesh (UV spheres built with numpy).

Room: x, y in [-3, 3], z in [-0.5, 3] (the floor touches the root sphere),
diffuse walls, the wall at y = -3 red and the one at x = -3 green (left and
right in the view); a 1 x 1 area light at z = 2.95 pointing down.
Camera: Haines' view, eye (2.1, 1.3, 1.7) looking at the origin, up +Z, 45 degrees.

Run as a script to write a .blend:
    python sample_scenes/sphere_flake.py OUT.blend --level 3
    blender -b --python sample_scenes/sphere_flake.py -- OUT.blend --level 3
"""
import math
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

ROOT_RADIUS = 0.5
ROOM_MIN = (-3.0, -3.0, -0.5)
ROOM_MAX = (3.0, 3.0, 3.0)
WHITE = (0.725, 0.71, 0.68)
RED = (0.63, 0.065, 0.05)
GREEN = (0.14, 0.45, 0.091)

LIGHT_SIZE = 1.0
LIGHT_HEIGHT = 2.95
LIGHT_POWER = 70.0  # watts: mean linear radiance of the image about 0.3 (Cycles, level 1 and 3)

CAMERA_EYE = (2.1, 1.3, 1.7)
CAMERA_TARGET = (0.0, 0.0, 0.0)
CAMERA_UP = (0.0, 0.0, 1.0)
CAMERA_FOV_DEG = 45.0

# (segments, rings) of each UV sphere by flake level: about 500k triangles at
# level 3, coarser deeper so level 5 (66430 spheres) stays buildable.
TESSELLATION = {0: (24, 12), 1: (24, 12), 2: (24, 12), 3: (24, 12), 4: (12, 6)}
TESSELLATION_DEEP = (8, 4)


def child_directions():
    """The 9 child directions in a parent's local frame (axis +Z), shape (9, 3)."""
    dirs = []
    for az in (15, 75, 135, 195, 255, 315):
        a = math.radians(az)
        dirs.append((math.cos(a), math.sin(a), 0.0))
    el = math.radians(54.74)
    for az in (45, 165, 285):
        a = math.radians(az)
        dirs.append((math.cos(el) * math.cos(a), math.cos(el) * math.sin(a), math.sin(el)))
    d = np.array(dirs, dtype=np.float64)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def rotations_z_to(axes):
    """(n, 3, 3) smallest rotations taking +Z to each unit axis (Rodrigues)."""
    axes = np.asarray(axes, dtype=np.float64).reshape(-1, 3)
    n = len(axes)
    c = axes[:, 2]  # cos of the angle: z . a
    v = np.stack([-axes[:, 1], axes[:, 0], np.zeros(n)], axis=1)  # z x a
    k = np.zeros((n, 3, 3))
    k[:, 0, 1], k[:, 0, 2] = -v[:, 2], v[:, 1]
    k[:, 1, 0], k[:, 1, 2] = v[:, 2], -v[:, 0]
    k[:, 2, 0], k[:, 2, 1] = -v[:, 1], v[:, 0]
    opposite = c < -1.0 + 1e-9
    scale = np.where(opposite, 0.0, 1.0 / np.where(opposite, 1.0, 1.0 + c))
    rot = np.eye(3)[None] + k + (k @ k) * scale[:, None, None]
    rot[opposite] = np.diag([1.0, -1.0, -1.0])  # half turn about x takes +Z to -Z
    return rot


def flake_spheres(level=1, radius=ROOT_RADIUS, centre=(0.0, 0.0, 0.0)):
    """Centres (n, 3) and radii (n,) of a sphereflake of the given level, the
    root first, then level by level."""
    dirs = child_directions()
    centres = [np.array([centre], dtype=np.float64)]
    radii = [np.array([radius], dtype=np.float64)]
    axes = np.array([[0.0, 0.0, 1.0]])
    for _ in range(int(level)):
        rot = rotations_z_to(axes)  # (n, 3, 3)
        world_dirs = np.einsum("nij,kj->nki", rot, dirs)  # (n, 9, 3)
        parent_r = radii[-1]
        new_centres = centres[-1][:, None, :] + world_dirs * (parent_r[:, None, None] * 4.0 / 3.0)
        centres.append(new_centres.reshape(-1, 3))
        radii.append(np.repeat(parent_r / 3.0, 9))
        axes = world_dirs.reshape(-1, 3)
        axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    return np.concatenate(centres), np.concatenate(radii)


def sphere_count(level):
    return sum(9 ** k for k in range(int(level) + 1))


def uv_sphere(segments=24, rings=12):
    """Unit UV sphere: vertices (2 + (rings-1)*segments, 3) and outward-wound
    triangles (2*segments*(rings-1), 3)."""
    s, r = int(segments), int(rings)
    if s < 3 or r < 2:
        raise ValueError("a UV sphere needs at least 3 segments and 2 rings")
    theta = np.pi * np.arange(1, r) / r  # polar angles of the inner rings
    phi = 2.0 * np.pi * np.arange(s) / s
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    ring = np.stack([st * np.cos(phi)[None], st * np.sin(phi)[None], np.broadcast_to(ct, (r - 1, s))], axis=-1)
    verts = np.concatenate([[[0.0, 0.0, 1.0]], ring.reshape(-1, 3), [[0.0, 0.0, -1.0]]])
    top, bottom = 0, len(verts) - 1
    j = np.arange(s)
    jn = (j + 1) % s
    tris = [np.stack([np.full(s, top), 1 + j, 1 + jn], axis=1)]
    for i in range(r - 2):
        a = 1 + i * s + j
        b = 1 + i * s + jn
        c = 1 + (i + 1) * s + j
        d = 1 + (i + 1) * s + jn
        tris.append(np.stack([a, c, d], axis=1))
        tris.append(np.stack([a, d, b], axis=1))
    last = 1 + (r - 2) * s
    tris.append(np.stack([last + j, np.full(s, bottom), last + jn], axis=1))
    return verts, np.concatenate(tris).astype(np.int32)


def spheres_mesh_arrays(centres, radii, segments=24, rings=12):
    """One vertex and triangle array for many UV spheres."""
    unit_v, unit_t = uv_sphere(segments, rings)
    centres = np.asarray(centres, dtype=np.float64)
    radii = np.asarray(radii, dtype=np.float64)
    verts = centres[:, None, :] + radii[:, None, None] * unit_v[None]
    offsets = (np.arange(len(centres), dtype=np.int64) * len(unit_v))[:, None, None]
    tris = unit_t[None].astype(np.int64) + offsets
    return verts.reshape(-1, 3), tris.reshape(-1, 3).astype(np.int32)


def tessellation_for_level(level):
    return TESSELLATION.get(int(level), TESSELLATION_DEEP)


def _quad(name, corners, inside, material):
    q = np.asarray(corners, dtype=np.float64)
    normal = np.cross(q[1] - q[0], q[2] - q[0])
    if np.dot(normal, np.asarray(inside) - q.mean(axis=0)) < 0:
        q = q[::-1]
    return common.mesh_object(name, q, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32), material)


def _room(white, red, green):
    (x0, y0, z0), (x1, y1, z1) = ROOM_MIN, ROOM_MAX
    inside = ((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2)
    _quad("Floor", [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0)], inside, white)
    _quad("Ceiling", [(x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)], inside, white)
    _quad("Red Wall", [(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)], inside, red)  # y = -3
    _quad("Green Wall", [(x0, y0, z0), (x0, y1, z0), (x0, y1, z1), (x0, y0, z1)], inside, green)  # x = -3
    _quad("Wall +X", [(x1, y0, z0), (x1, y1, z0), (x1, y1, z1), (x1, y0, z1)], inside, white)
    _quad("Wall +Y", [(x0, y1, z0), (x1, y1, z0), (x1, y1, z1), (x0, y1, z1)], inside, white)


def build(level=1, resolution=(512, 512), segments=None, rings=None, light_power=None):
    """Build the scene (the file is reset first) and return it.

    segments/rings override the UV-sphere tessellation (default by level:
    24 x 12 up to level 3, 12 x 6 at 4, 8 x 4 beyond)."""
    scene = common.reset()
    common.set_render_settings(scene, resolution=resolution)

    white = common.diffuse("White", WHITE)
    red = common.diffuse("Red", RED)
    green = common.diffuse("Green", GREEN)
    glass = common.glass("Glass")
    _room(white, red, green)

    seg_default, ring_default = tessellation_for_level(level)
    segments = int(segments or seg_default)
    rings = int(rings or ring_default)
    centres, radii = flake_spheres(level)
    verts, tris = spheres_mesh_arrays(centres, radii, segments, rings)
    flake = common.mesh_object("Sphere Flake", verts, tris, glass, smooth=True)
    flake["ilv_sphere_count"] = len(radii)
    flake["ilv_level"] = int(level)
    flake["ilv_segments"] = segments
    flake["ilv_rings"] = rings

    light = bpy.data.lights.new("Area Light", "AREA")
    light.shape = "SQUARE"
    light.size = LIGHT_SIZE
    light.energy = float(LIGHT_POWER if light_power is None else light_power)
    light.color = (1.0, 1.0, 1.0)
    light_obj = bpy.data.objects.new("Area Light", light)
    scene.collection.objects.link(light_obj)
    light_obj.location = (0.0, 0.0, LIGHT_HEIGHT)  # an area light emits along its -Z: down

    common.camera("Camera", CAMERA_EYE, CAMERA_TARGET, CAMERA_UP, CAMERA_FOV_DEG)
    scene["ilv_scene_name"] = f"sphere_flake_{int(level)}"
    return scene


def _add_arguments(parser):
    parser.add_argument("--level", type=int, default=1, help="recursion level (default 1)")
    parser.add_argument("--segments", type=int, default=None)
    parser.add_argument("--rings", type=int, default=None)
    return ["level", "segments", "rings"]


if __name__ == "__main__":
    common.main(build, description=__doc__, add_arguments=_add_arguments)
