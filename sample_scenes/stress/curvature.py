"""Stress scene curvature: many small spheres and a creased mesh.

An irradiance-cache record is valid over a sphere of about its harmonic mean distance d_avg; on a
small sphere the normal turns through 90 degrees within a few centimetres, so the records are
either tiny (many of them) or too large for the surface (the normal criterion rejects them late:
blotches across the spheres, light and shadow smeared between neighbours). The creased mesh, a
folding screen whose panels meet at 90-degree creases (flat shaded), gives every concave crease
a dark corner and every convex one a bright edge that records larger than a panel blur.

Layout (metres, Z up): a closed room x in [-2, 2], y in [-2, 2], z in [0, 2.5]. 150 low-poly
spheres (10 segments x 6 rings, smooth shaded) of radius 3-8 cm on the floor in x in [-1.4, 0.2],
y in [-0.4, 1.2], placed at random (seed 16) without overlapping. The folding screen: 6 panels of
0.28 m x 1.0 m zig-zagging from (0.3, 0.5) to (1.5, 0.7) in plan, 90 degrees at every crease.
The only light: a 40 W point light (radius 0.1 m) at (-0.5, -0.3, 2.1). The camera at
(-0.4, -1.8, 1.5) looks down at the spheres and the screen. Mean radiance of the Cycles image
about 0.3 (Standard view). About 15,000 triangles.

Run as a script to write a .blend:
    python sample_scenes/stress/curvature.py OUT.blend
    python -m ilv_engine render stress_curvature --method ilv --resolution 128 128 --out X.exr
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

ROOM_LO, ROOM_HI = (-2.0, -2.0, 0.0), (2.0, 2.0, 2.5)
SPHERE_COUNT = 150
SPHERE_RADII = (0.03, 0.08)
SPHERE_AREA = ((-1.4, -0.4), (0.2, 1.2))  # (x, y) corners of the floor patch the spheres stand on
SPHERE_SEGMENTS, SPHERE_RINGS = 10, 6
SEED = 16
SCREEN_START, SCREEN_STEP, SCREEN_PANELS, SCREEN_HEIGHT = (0.3, 0.5), 0.2, 6, 1.0
LIGHT_POSITION, LIGHT_POWER, LIGHT_RADIUS = (-0.5, -0.3, 2.1), 40.0, 0.1
CAMERA_EYE, CAMERA_TARGET, CAMERA_FOV_DEG = (-0.4, -1.8, 1.5), (0.0, 0.5, 0.3), 60.0

WHITE = (0.8, 0.8, 0.8)
FLOOR = (0.55, 0.55, 0.55)
SPHERE_COLOURS = ((0.8, 0.25, 0.2), (0.25, 0.6, 0.3), (0.25, 0.35, 0.8), (0.85, 0.75, 0.3))
SCREEN = (0.75, 0.7, 0.6)


def sphere(radius, segments=SPHERE_SEGMENTS, rings=SPHERE_RINGS):
    """A UV sphere about the origin: ``rings`` bands from the south pole to the north pole."""
    theta = np.linspace(0.0, np.pi, rings + 1)
    profile = np.stack([radius * np.sin(theta), -radius * np.cos(theta)], axis=1)
    profile[[0, -1], 0] = 0.0  # exact poles (revolve closes them with fans)
    return shapes.revolve(profile, segments=segments)


def sphere_layout(count=SPHERE_COUNT, seed=SEED):
    """(centres (n, 3), radii (n,)) of spheres resting on the floor in SPHERE_AREA, none overlapping
    (dart throwing with a fixed seed: the same layout every build)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(SPHERE_AREA[0]), np.asarray(SPHERE_AREA[1])
    centres, radii = np.zeros((0, 3)), np.zeros(0)
    while len(radii) < count:
        r = rng.uniform(*SPHERE_RADII, size=64)
        xy = rng.uniform(lo, hi, size=(64, 2))
        for c, rad in zip(np.column_stack([xy, r]), r):  # a few hundred darts at build time only
            gap = np.linalg.norm(centres - c, axis=1) - radii - rad
            if len(radii) < count and (gap.size == 0 or gap.min() > 0.005):
                centres, radii = np.vstack([centres, c]), np.append(radii, rad)
    return centres, radii


def folding_screen():
    """The creased mesh: SCREEN_PANELS vertical panels zig-zagging at 45 degrees to x, so two
    neighbours meet at 90 degrees; one quad per panel (normals toward -y x +z side, flat shaded)."""
    k = np.arange(SCREEN_PANELS + 1)
    x = SCREEN_START[0] + SCREEN_STEP * k
    y = SCREEN_START[1] + SCREEN_STEP * (k % 2)
    points = np.stack([np.stack([x, y, np.zeros_like(x)], axis=1),
                       np.stack([x, y, np.full_like(x, SCREEN_HEIGHT)], axis=1)])
    return shapes.grid(points)  # rows: bottom, top; quad normal = d/du x d/dv = +x x +z = -y side


def build(resolution=(512, 512), light_power=None):
    """Build the scene (the file is reset first) and return it."""
    scene = common.reset()
    common.set_render_settings(scene, resolution=resolution)
    white, floor = common.diffuse("White", WHITE), common.diffuse("Floor", FLOOR)
    for name, shape in parts.room_panels(ROOM_LO, ROOM_HI).items():
        common.shape_object(name, shape, floor if name == "Floor" else white)

    centres, radii = sphere_layout()
    colours = [common.diffuse(f"Sphere {i}", c) for i, c in enumerate(SPHERE_COLOURS)]
    for i, colour in enumerate(colours):  # one object per colour: its spheres merged
        group = [shapes.transformed(sphere(r), offset=c) for c, r in zip(centres[i::4], radii[i::4])]
        common.shape_object(f"Spheres {i}", shapes.merge(*group), colour, smooth=True)
    common.shape_object("Folding Screen", folding_screen(), common.diffuse("Screen", SCREEN))

    light = bpy.data.lights.new("Lamp", "POINT")
    light.energy = float(LIGHT_POWER if light_power is None else light_power)
    light.shadow_soft_size = LIGHT_RADIUS
    light_obj = bpy.data.objects.new("Lamp", light)
    scene.collection.objects.link(light_obj)
    light_obj.location = LIGHT_POSITION

    common.camera("Camera", CAMERA_EYE, CAMERA_TARGET, fov_deg=CAMERA_FOV_DEG)
    scene["ilv_scene_name"] = "stress_curvature"
    return scene


if __name__ == "__main__":
    common.main(build, description=__doc__)
