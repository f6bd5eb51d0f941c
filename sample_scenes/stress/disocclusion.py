"""Stress scene disocclusion: an occluder close to the camera in front of a detailed background.

A column stands 1 m in front of the camera; behind it the back wall is a checker of coloured tiles
and small boxes stand on the floor before it. The orbit (30 degrees about the room centre) sweeps
the column about 25 degrees across the image, so every frame uncovers background the last one did
not see: the render cache has no points there (holes filled from neighbours, new samples first
where the priority finds them) and the ILV cache no records there.

Layout (metres, Z up): a closed room x in [-2.5, 2.5], y in [-2.5, 2.5], z in [0, 2.6]. The column
0.25 x 0.25 m, floor to ceiling, centred at (0.1, -1.0). The back wall (y = 2.5) carries 10 x 6
tiles of 0.25 m (3 cm deep, 2 cm joints) in four colours, x in [-1.35, 1.35], z in [0.5, 2.1];
30 boxes of 10-25 cm (seed 16) stand on the floor in x in [-1.8, 1.8], y in [1.3, 2.3]. The only
light: a 1.2 m square area light of 45 W facing down at (0, 0.3, 2.55). The camera at
(0, -2.0, 1.3) looks at the back wall past the column. Mean radiance of the Cycles image about
0.3 (Standard view).

Run as a script to write a .blend:
    python sample_scenes/stress/disocclusion.py OUT.blend
    python -m ilv_engine render stress_disocclusion --method ilv --resolution 128 128 --out X.exr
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

ROOM_LO, ROOM_HI = (-2.5, -2.5, 0.0), (2.5, 2.5, 2.6)
COLUMN_CENTRE, COLUMN_WIDTH = (0.1, -1.0), 0.25
TILES, TILE_SIZE, TILE_JOINT, TILE_DEPTH, TILES_LO = (10, 6), 0.25, 0.02, 0.03, (-1.35, 0.5)
BOX_COUNT, BOX_SIZES, BOX_AREA, SEED = 30, (0.1, 0.25), ((-1.8, 1.3), (1.8, 2.3)), 16
COLOURS = ((0.8, 0.2, 0.15), (0.2, 0.55, 0.25), (0.2, 0.3, 0.75), (0.85, 0.75, 0.25))
WHITE = (0.8, 0.8, 0.8)
COLUMN = (0.6, 0.6, 0.6)
LIGHT_POSITION, LIGHT_SIZE, LIGHT_POWER = (0.0, 0.3, 2.55), 1.2, 45.0
CAMERA_EYE, CAMERA_TARGET, CAMERA_FOV_DEG = (0.0, -2.0, 1.3), (0.0, 2.5, 1.0), 60.0


def tiles():
    """The back wall's tiles: a list (one per colour) of box shapes, coloured as a checker of four."""
    wall_y = ROOM_HI[1]
    groups = [[] for _ in COLOURS]
    for i in range(TILES[0]):
        for j in range(TILES[1]):
            x0 = TILES_LO[0] + i * TILE_SIZE + TILE_JOINT / 2
            z0 = TILES_LO[1] + j * TILE_SIZE + TILE_JOINT / 2
            size = TILE_SIZE - TILE_JOINT
            box = shapes.box((x0, wall_y - TILE_DEPTH, z0), (x0 + size, wall_y, z0 + size))
            groups[(i % 2) + 2 * (j % 2)].append(box)
    return groups


def floor_boxes():
    """BOX_COUNT boxes on the floor before the back wall (fixed seed), a list of shapes per colour."""
    rng = np.random.default_rng(SEED)
    lo, hi = np.asarray(BOX_AREA[0]), np.asarray(BOX_AREA[1])
    size = rng.uniform(*BOX_SIZES, size=(BOX_COUNT, 3))
    corner = rng.uniform(lo, hi - size[:, :2])
    groups = [[] for _ in COLOURS]
    for k in range(BOX_COUNT):
        low = (corner[k, 0], corner[k, 1], 0.0)
        groups[k % len(COLOURS)].append(shapes.box(low, (low[0] + size[k, 0], low[1] + size[k, 1], size[k, 2])))
    return groups


def build(resolution=(512, 512), light_power=None):
    """Build the scene (the file is reset first) and return it."""
    scene = common.reset()
    common.set_render_settings(scene, resolution=resolution)
    white = common.diffuse("White", WHITE)
    for name, shape in parts.room_panels(ROOM_LO, ROOM_HI).items():
        common.shape_object(name, shape, white)
    colours = [common.diffuse(f"Colour {k}", c) for k, c in enumerate(COLOURS)]
    for k, (tile_group, box_group) in enumerate(zip(tiles(), floor_boxes())):
        common.shape_object(f"Tiles {k}", shapes.merge(*tile_group), colours[k])
        common.shape_object(f"Boxes {k}", shapes.merge(*box_group), colours[k])
    h = COLUMN_WIDTH / 2
    column = shapes.box((COLUMN_CENTRE[0] - h, COLUMN_CENTRE[1] - h, 0.0),
                        (COLUMN_CENTRE[0] + h, COLUMN_CENTRE[1] + h, ROOM_HI[2]))
    common.shape_object("Column", column, common.diffuse("Column", COLUMN))

    light = bpy.data.lights.new("Area Light", "AREA")
    light.energy = float(LIGHT_POWER if light_power is None else light_power)
    light.shape = "SQUARE"
    light.size = LIGHT_SIZE
    light_obj = bpy.data.objects.new("Area Light", light)
    scene.collection.objects.link(light_obj)
    light_obj.location = LIGHT_POSITION  # an area light faces down its -Z

    common.camera("Camera", CAMERA_EYE, CAMERA_TARGET, fov_deg=CAMERA_FOV_DEG)
    scene["ilv_scene_name"] = "stress_disocclusion"
    return scene


if __name__ == "__main__":
    common.main(build, description=__doc__)
