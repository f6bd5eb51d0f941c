"""A user scene: a small textured room lit by an HDRI through a window opening.

Room x in [-2, 2], y in [-2.5, 2.5], z in [0, 2.6] (metres), closed but for a window opening in the
wall at x = 2 (y in [-0.7, 0.7], z in [0.9, 2.1], a 0.15 m deep reveal). Materials (every texture
generated with numpy by ``textures.py`` and packed into the file):
  - "Wood Floor": boards on Base Color, a roughness map on Roughness (Principled, specular 0.5);
  - "Brick" (the back wall, y = 2.5) and "Plaster" (the other walls): colour + a tangent-space
    normal map through a Normal Map node;
  - "Rug": an image over the rug's whole face (diffuse);
  - "Table Wood": the floor's wood images again (one image shared by two materials), on a table;
  - "Cabinet", "Ceiling": constant materials.
World: Blender's bundled "city" HDRI (clear sky and sun, 47 degrees high), turned about Z by a
Mapping node so the sun shines through the window onto the floor and the rug; plus a weak area
light under the ceiling. The camera stands in a corner and sees the window (the sky through it).

Run as a script to write a .blend:
    python sample_scenes/textured_interior.py OUT.blend
    blender -b --python sample_scenes/textured_interior.py -- OUT.blend
"""
import os
import sys

try:
    if not __package__:
        raise ImportError
    from . import common, shapes, textures
except ImportError:
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from sample_scenes import common, shapes, textures

import bpy

ROOM_MIN = (-2.0, -2.5, 0.0)
ROOM_MAX = (2.0, 2.5, 2.6)
WINDOW = {"y": (-0.7, 0.7), "z": (0.9, 2.1), "depth": 0.15}  # in the wall x = ROOM_MAX[0]
HDRI = "city"
HDRI_STRENGTH = 3.0
HDRI_ROTATION_DEG = -21.0  # the sun (image azimuth -36 degrees) to azimuth -15: through the window
LIGHT_POWER = 20.0  # watts, a 1 m square area light under the ceiling (weak: the HDRI leads)
CAMERA_EYE = (-1.75, -2.25, 1.55)
CAMERA_TARGET = (0.9, 0.9, 0.85)
CAMERA_FOV_DEG = 75.0

X_AXIS, Y_AXIS, Z_AXIS = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)


def _materials():
    wood_colour, wood_roughness = textures.wood_planks()
    wood = common.packed_image("Wood Boards", wood_colour)
    wood_rough = common.packed_image("Wood Roughness", wood_roughness, non_color=True)
    brick_colour, brick_normal = textures.bricks()
    plaster_colour, plaster_normal = textures.plaster()

    def wooden(name):
        mat = common.principled(name, (0.3, 0.16, 0.07), roughness=0.4, specular_ior_level=0.5)
        bsdf = common.bsdf_of(mat)
        common.image_node(mat, wood, to=bsdf.inputs["Base Color"], location=(-400, 200))
        common.image_node(mat, wood_rough, to=bsdf.inputs["Roughness"], location=(-400, -100))
        return mat

    def walled(name, colour, normal, strength, viewport):
        mat = common.principled(name, viewport, roughness=0.85, specular_ior_level=0.3)
        common.image_node(mat, common.packed_image(name + " Colour", colour),
                          to=common.bsdf_of(mat).inputs["Base Color"], location=(-400, 200))
        common.normal_mapped(mat, common.packed_image(name + " Normal", normal, non_color=True),
                             strength=strength)
        return mat

    rug = common.principled("Rug", (0.12, 0.06, 0.06), roughness=1.0)
    common.image_node(rug, common.packed_image("Rug Pattern", textures.rug()),
                      to=common.bsdf_of(rug).inputs["Base Color"])
    return {
        "floor": wooden("Wood Floor"), "table": wooden("Table Wood"), "rug": rug,
        "brick": walled("Brick", brick_colour, brick_normal, 1.0, (0.3, 0.1, 0.06)),
        "plaster": walled("Plaster", plaster_colour, plaster_normal, 0.6, (0.6, 0.55, 0.47)),
        "ceiling": common.diffuse("Ceiling", (0.75, 0.74, 0.72)),
        "cabinet": common.principled("Cabinet", (0.18, 0.32, 0.33), roughness=0.45, specular_ior_level=0.5),
    }


def _window_wall(centre):
    """The wall x = x1 with the opening: four panels around it and the reveal's four sides."""
    (_, y0, z0), (x1, y1, z1) = ROOM_MIN, ROOM_MAX
    (wy0, wy1), (wz0, wz1), depth = WINDOW["y"], WINDOW["z"], WINDOW["depth"]
    rects = [((y0, z0), (y1, wz0)), ((y0, wz1), (y1, z1)), ((y0, wz0), (wy0, wz1)), ((wy1, wz0), (y1, wz1))]
    parts = [shapes.panel([(x1, a, b), (x1, c, b), (x1, c, d), (x1, a, d)], centre, Y_AXIS, Z_AXIS, 2.0)
             for (a, b), (c, d) in rects]
    xo = x1 + depth  # the reveal faces the opening's axis (y = 0, z = its middle)
    axis = (x1, 0.5 * (wy0 + wy1), 0.5 * (wz0 + wz1))
    for z in (wz0, wz1):
        parts.append(shapes.panel([(x1, wy0, z), (xo, wy0, z), (xo, wy1, z), (x1, wy1, z)], axis,
                                  X_AXIS, Y_AXIS, 2.0))
    for y in (wy0, wy1):
        parts.append(shapes.panel([(x1, y, wz0), (xo, y, wz0), (xo, y, wz1), (x1, y, wz1)], axis,
                                  X_AXIS, Z_AXIS, 2.0))
    return shapes.merge(*parts)


def _room(mats):
    (x0, y0, z0), (x1, y1, z1) = ROOM_MIN, ROOM_MAX
    centre = (0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (z0 + z1))
    floor = shapes.panel([(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0)], centre, X_AXIS, Y_AXIS, 1.6)
    common.shape_object("Floor", floor, mats["floor"])
    ceiling = shapes.panel([(x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)], centre, X_AXIS, Y_AXIS)
    common.shape_object("Ceiling", ceiling, mats["ceiling"])
    back = shapes.panel([(x0, y1, z0), (x1, y1, z0), (x1, y1, z1), (x0, y1, z1)], centre, X_AXIS, Z_AXIS, 1.0)
    common.shape_object("Back Wall", back, mats["brick"])
    front = shapes.panel([(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)], centre, X_AXIS, Z_AXIS, 2.0)
    left = shapes.panel([(x0, y0, z0), (x0, y1, z0), (x0, y1, z1), (x0, y0, z1)], centre, Y_AXIS, Z_AXIS, 2.0)
    common.shape_object("Plaster Walls", shapes.merge(front, left), mats["plaster"])
    common.shape_object("Window Wall", _window_wall(centre), mats["plaster"])


def _furniture(mats):
    rug = shapes.quad([(-0.5, -0.6, 0.006), (1.1, -0.6, 0.006), (1.1, 1.8, 0.006), (-0.5, 1.8, 0.006)])
    common.shape_object("Rug", rug, mats["rug"])
    top = shapes.box((-0.95, 0.6, 0.72), (0.25, 1.3, 0.76), metres_per_tile=1.6)
    legs = [shapes.box((x, y, 0.0), (x + 0.05, y + 0.05, 0.72), metres_per_tile=1.6)
            for x in (-0.9, 0.15) for y in (0.65, 1.2)]
    common.shape_object("Table", shapes.merge(top, *legs), mats["table"])
    common.shape_object("Cabinet", shapes.box((-1.85, 2.0, 0.0), (-0.85, 2.48, 0.9)), mats["cabinet"])


def build(resolution=(512, 512), light_power=None, hdri=HDRI):
    """Build the scene (the file is reset first) and return it."""
    scene = common.reset()
    common.set_render_settings(scene, resolution=resolution)
    mats = _materials()
    _room(mats)
    _furniture(mats)
    common.set_world_hdri(scene, hdri, strength=HDRI_STRENGTH, rotation_z_deg=HDRI_ROTATION_DEG)

    light = bpy.data.lights.new("Area Light", "AREA")
    light.shape = "SQUARE"
    light.size = 1.0
    light.energy = float(LIGHT_POWER if light_power is None else light_power)
    light_obj = bpy.data.objects.new("Area Light", light)
    scene.collection.objects.link(light_obj)
    light_obj.location = (0.0, 0.0, ROOM_MAX[2] - 0.02)  # emits along its -Z: down

    common.camera("Camera", CAMERA_EYE, CAMERA_TARGET, fov_deg=CAMERA_FOV_DEG)
    scene["ilv_scene_name"] = "textured_interior"
    return scene


if __name__ == "__main__":
    common.main(build, description=__doc__)
