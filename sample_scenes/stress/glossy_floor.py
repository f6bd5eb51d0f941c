"""Stress scene glossy_floor: a glossy floor whose reflections move with the eye.

The floor is a Principled BSDF of roughness 0.2 (metallic 0, specular 0.5): its glossy lobe is
narrow, so what it shows depends on where the eye is. Diffuse irradiance records do not depend on
the eye, glossy ones do (the paper's view-dependent records and the render cache's reprojected
points keep a reflection where the last view saw it): the orbit drags or smears the reflections of
the coloured objects and of the lit walls.

Layout (metres, Z up): a closed room x in [-2.5, 2.5], y in [-2.5, 2.5], z in [0, 2.6]; the walls
diffuse: the back one white, the left one red, the right one blue-grey. On the floor: a red box
(0.6 m cube), a tall yellow box (0.35 x 0.35 x 1.1 m), a green box (0.9 x 0.4 x 0.35 m). The only
light: a 1 m square area light of 70 W facing down at (0, 0.4, 2.55). The camera at
(0.3, -2.1, 1.1) looks across the floor at the objects, so the floor shows their reflections at a
grazing angle. Mean radiance of the Cycles image about 0.22 (Standard view).

Run as a script to write a .blend:
    python sample_scenes/stress/glossy_floor.py OUT.blend
    python -m ilv_engine render stress_glossy_floor --method ilv --resolution 128 128 --out X.exr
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

ROOM_LO, ROOM_HI = (-2.5, -2.5, 0.0), (2.5, 2.5, 2.6)
FLOOR_COLOUR, FLOOR_ROUGHNESS, FLOOR_SPECULAR = (0.12, 0.11, 0.1), 0.2, 0.5
WALLS = {"Wall -X": (0.7, 0.2, 0.15), "Wall +X": (0.35, 0.45, 0.6)}  # the others white
WHITE = (0.8, 0.8, 0.8)
OBJECTS = {  # name -> (lo, hi, diffuse colour)
    "Red Box": ((-1.1, 0.6, 0.0), (-0.5, 1.2, 0.6), (0.8, 0.15, 0.1)),
    "Yellow Box": ((0.2, 1.2, 0.0), (0.55, 1.55, 1.1), (0.85, 0.7, 0.15)),
    "Green Box": ((0.6, 0.1, 0.0), (1.5, 0.5, 0.35), (0.15, 0.55, 0.2)),
}
LIGHT_POSITION, LIGHT_SIZE, LIGHT_POWER = (0.0, 0.4, 2.55), 1.0, 70.0
CAMERA_EYE, CAMERA_TARGET, CAMERA_FOV_DEG = (0.3, -2.1, 1.1), (0.0, 1.0, 0.3), 60.0


def build(resolution=(512, 512), light_power=None):
    """Build the scene (the file is reset first) and return it."""
    scene = common.reset()
    common.set_render_settings(scene, resolution=resolution)
    white = common.diffuse("White", WHITE)
    floor = common.principled("Glossy Floor", FLOOR_COLOUR, roughness=FLOOR_ROUGHNESS, metallic=0.0,
                              specular_ior_level=FLOOR_SPECULAR)
    for name, shape in parts.room_panels(ROOM_LO, ROOM_HI).items():
        material = floor if name == "Floor" else (common.diffuse(name, WALLS[name]) if name in WALLS else white)
        common.shape_object(name, shape, material)
    for name, (lo, hi, colour) in OBJECTS.items():
        common.shape_object(name, shapes.box(lo, hi), common.diffuse(name, colour))

    light = bpy.data.lights.new("Area Light", "AREA")
    light.energy = float(LIGHT_POWER if light_power is None else light_power)
    light.shape = "SQUARE"
    light.size = LIGHT_SIZE
    light_obj = bpy.data.objects.new("Area Light", light)
    scene.collection.objects.link(light_obj)
    light_obj.location = LIGHT_POSITION  # an area light faces down its -Z: the floor

    common.camera("Camera", CAMERA_EYE, CAMERA_TARGET, fov_deg=CAMERA_FOV_DEG)
    scene["ilv_scene_name"] = "stress_glossy_floor"
    return scene


if __name__ == "__main__":
    common.main(build, description=__doc__)
