"""Stress scene "small_source" (issue 16): a small bright indirect source lights the room.

A narrow spot light, whose cone falls entirely on a small white patch on a wall, is the only light:
nearly all the light the rest of the room gets is reflected by that patch. Seen from a shading point
the patch is a tiny, very bright region of the hemisphere, which a hemisphere gather of a few hundred
directions hits only by chance: irradiance-cache records come out noisy and differ from their
neighbours (blotches), and records made before a bright hit disagree with those made after.

Layout (metres, Z up): a closed room x in [-1.5, 1.5], y in [-1.75, 1.75], z in [0, 2.5], grey walls
(albedo 0.55), floor 0.5, ceiling 0.7; a white patch (albedo 0.9, 0.5 m square) 5 mm in front of the
wall x = -1.5, centred at y = 0.3, z = 1.1; a box and a low cabinet on the floor. A SPOT light (6 kW,
9 degree cone, radius 0) under the ceiling at (0.3, 0.3, 2.3) aimed at the patch's centre: its cone's
footprint (about 0.35 x 0.42 m) stays inside the patch. The spot itself is not seen (radius 0). The
camera stands 1.6 m from the room's axis, toward the corner x = 1.5, y = -1.75, at 1.5 m and looks
across the room at the patch and the lit walls; the orbit (20 degrees about the room's centre, toward
the wall x = 1.5) keeps it inside the room. Path tracing finds the patch only by chance too: Cycles
needs 1024 spp or more here for a clean reference. Cycles 128 x 128, 256 spp:
mean radiance about 0.2 (Standard view; the spot-lit part of the patch about 25).

Run as a script to write a .blend:
    python sample_scenes/stress/small_source.py OUT.blend
    blender -b --python sample_scenes/stress/small_source.py -- OUT.blend
"""
import math
import os
import sys

try:
    if not __package__:
        raise ImportError
    from .. import common, shapes
    from . import fast_orbit, parts
except ImportError:
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    from sample_scenes import common, shapes
    from sample_scenes.stress import fast_orbit, parts

ROOM_MIN = (-1.5, -1.75, 0.0)
ROOM_MAX = (1.5, 1.75, 2.5)
PATCH_CENTRE = (-1.495, 0.3, 1.1)  # on the wall x = -1.5, facing +x
PATCH_SIZE = 0.5
SPOT_LOCATION = (0.3, 0.3, 2.3)
SPOT_POWER = 6000.0  # watts (Cycles' spot: the intensity of a point light of that power inside the cone)
SPOT_SIZE_DEG = 9.0  # the cone's full angle: its footprint on the patch is about 0.35 x 0.42 m
CAMERA_EYE = (0.92, -1.31, 1.5)
CAMERA_TARGET = (-1.0, 0.5, 1.0)
CAMERA_FOV_DEG = 65.0


def build(resolution=(512, 512), light_power=None):
    """Build the scene (the file is reset first) and return it."""
    scene = common.reset()
    common.set_render_settings(scene, resolution=resolution)
    panels = parts.room_panels(ROOM_MIN, ROOM_MAX)
    walls = shapes.merge(*(panels[k] for k in ("Wall -X", "Wall +X", "Wall -Y", "Wall +Y")))
    common.shape_object("Walls", walls,
                        common.diffuse("Walls", (0.55, 0.55, 0.55)))
    common.shape_object("Floor", panels["Floor"], common.diffuse("Floor", (0.5, 0.48, 0.45)))
    common.shape_object("Ceiling", panels["Ceiling"], common.diffuse("Ceiling", (0.7, 0.7, 0.7)))
    x, y, z = PATCH_CENTRE
    h = 0.5 * PATCH_SIZE
    patch = shapes.panel([(x, y - h, z - h), (x, y + h, z - h), (x, y + h, z + h), (x, y - h, z + h)],
                         (0.0, y, z), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    common.shape_object("White Patch", patch, common.diffuse("White Patch", (0.9, 0.9, 0.9)))
    common.shape_object("Box", shapes.box((-0.7, -0.6, 0.0), (-0.2, -0.1, 0.6)),
                        common.diffuse("Box", (0.6, 0.35, 0.2)))
    common.shape_object("Cabinet", shapes.box((-0.5, 1.25, 0.0), (0.7, 1.75, 0.8)),
                        common.diffuse("Cabinet", (0.25, 0.4, 0.55)))

    spot = fast_orbit.light(scene, "Spot", "SPOT", SPOT_POWER if light_power is None else light_power,
                            SPOT_LOCATION, PATCH_CENTRE)
    spot.data.spot_size = math.radians(SPOT_SIZE_DEG)
    spot.data.spot_blend = 0.05
    spot.data.shadow_soft_size = 0.0  # a point source: nothing of it is seen, only the patch it lights
    common.camera("Camera", CAMERA_EYE, CAMERA_TARGET, fov_deg=CAMERA_FOV_DEG)
    scene["ilv_scene_name"] = "stress_small_source"
    return scene


if __name__ == "__main__":
    common.main(build, description=__doc__)
