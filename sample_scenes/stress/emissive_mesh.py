"""Stress scene "emissive_mesh" (issue 16): an emissive mesh is the only light (no lamp object).

The room is lit by a glowing strip (a quad of Principled emission) hanging under the ceiling:
direct light comes from sampling the emissive triangles, not a lamp, and every bounce sees a long,
thin, bright emitter, so the gathers of the indirect light and the records made from them are
noisier than under a lamp of the same power; the strip's light on the ceiling right above it is steep.

Layout (metres, Z up): a closed room x in [-2, 2], y in [-2.5, 2.5], z in [0, 2.7]; off-white walls,
an orange wall at x = -2, a grey floor. The strip: a quad 2.0 m long along y and 0.12 m wide at
z = 2.3, centred over the room, emitting from both sides (Cycles' and the core's mesh emitters are
two-sided: it lights the ceiling too); Principled base (0.8, 0.8, 0.8), emission colour
(1, 0.95, 0.85) at strength 15 (its radiance), about 23 W. (A quad rather than a thin box: Cycles'
emissive triangles cost per sample, and a box's 12 took the 256 spp reference past 10 s.)
A table (0.75 m), a box and a cabinet; no bpy light object. The camera stands 2 m from the room's
axis, toward the corner x = 2, y = -2.5, at 1.4 m and looks across the room at the orange wall,
seeing the strip; the orbit (20 degrees about the room's centre, toward the wall x = 2) keeps it
inside. Cycles 128 x 128, 256 spp: mean radiance about 0.3 (Standard view).

Run as a script to write a .blend:
    python sample_scenes/stress/emissive_mesh.py OUT.blend
    blender -b --python sample_scenes/stress/emissive_mesh.py -- OUT.blend
"""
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

ROOM_MIN = (-2.0, -2.5, 0.0)
ROOM_MAX = (2.0, 2.5, 2.7)
STRIP = {"length": 2.0, "width": 0.12, "height": 2.3}  # along y, centred on the room's axis
EMISSION_COLOUR = (1.0, 0.95, 0.85)
EMISSION_STRENGTH = 15.0  # the strip's radiance (Principled: Emission Strength with a white colour)
CAMERA_EYE = (1.0, -1.75, 1.4)
CAMERA_TARGET = (-1.0, 1.5, 1.2)
CAMERA_FOV_DEG = 65.0


def build(resolution=(512, 512), emission_strength=None):
    """Build the scene (the file is reset first) and return it."""
    scene = common.reset()
    common.set_render_settings(scene, resolution=resolution)
    panels = parts.room_panels(ROOM_MIN, ROOM_MAX)
    common.shape_object("Walls", shapes.merge(*(panels[k] for k in ("Wall +X", "Wall -Y", "Wall +Y", "Ceiling"))),
                        common.diffuse("Walls", (0.75, 0.73, 0.7)))
    common.shape_object("Orange Wall", panels["Wall -X"], common.diffuse("Orange Wall", (0.75, 0.35, 0.1)))
    common.shape_object("Floor", panels["Floor"], common.diffuse("Floor", (0.45, 0.45, 0.45)))
    strength = EMISSION_STRENGTH if emission_strength is None else emission_strength
    glow = common.principled("Glow", (0.8, 0.8, 0.8), emission=EMISSION_COLOUR, emission_strength=strength)
    x, y, z = 0.5 * STRIP["width"], 0.5 * STRIP["length"], STRIP["height"]
    common.shape_object("Glowing Strip", shapes.quad([(-x, -y, z), (x, -y, z), (x, y, z), (-x, y, z)]), glow)
    wood = common.diffuse("Wood", (0.45, 0.28, 0.14))
    common.shape_object("Table", fast_orbit.table((-1.2, -0.5), (0.0, 0.5, 0.75)), wood)
    common.shape_object("Box", shapes.box((0.6, 0.8, 0.0), (1.2, 1.4, 0.5)), common.diffuse("Box", (0.2, 0.45, 0.6)))
    common.shape_object("Cabinet", shapes.box((-1.9, 1.3, 0.0), (-1.4, 2.4, 1.1)),
                        common.diffuse("Cabinet", (0.6, 0.6, 0.58)))
    common.camera("Camera", CAMERA_EYE, CAMERA_TARGET, fov_deg=CAMERA_FOV_DEG)
    scene["ilv_scene_name"] = "stress_emissive_mesh"
    return scene


if __name__ == "__main__":
    common.main(build, description=__doc__)
