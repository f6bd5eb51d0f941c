"""A user scene: a product shot under a studio HDRI.

Three objects on a cyclorama (a floor curving up into a back wall, x in [-3, 3], the floor at
z = 0 from y = -2.5 to 1, a 1 m radius bend, the wall at y = 2 up to z = 3):
  - "Brushed Metal", a vase (a surface of revolution): Principled Metallic 1, Roughness 0.25
    with a brushed roughness map (Non-Color image) linked to Roughness;
  - "Glass", a drop (a closed surface of revolution): clear glass, IOR 1.5;
  - "Rubber", a tyre lying flat (a torus): a dark Diffuse BSDF whose Normal comes from a Bump
    node fed by a tread height map (Non-Color image);
  - "Backdrop", the cyclorama: Principled Base Color = a Mix (RGBA) of two colours whose Factor
    is a ColorRamp (Ease) of the Generated Z coordinate (Texture Coordinate -> Separate XYZ).
World: Blender's bundled "studio" HDRI (soft boxes), turned about Z by a Mapping node so a soft
box lights the objects from the front left. Textures are generated with numpy and packed.

Run as a script to write a .blend:
    python sample_scenes/product_shot.py OUT.blend
    blender -b --python sample_scenes/product_shot.py -- OUT.blend
"""
import os
import sys

import numpy as np

try:
    if not __package__:
        raise ImportError
    from . import common, shapes, textures
except ImportError:
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from sample_scenes import common, shapes, textures

HDRI = "studio"
HDRI_STRENGTH = 0.6
HDRI_ROTATION_DEG = 40.0
BACKDROP_LOW = (0.55, 0.52, 0.48)  # the floor's colour (Generated Z = 0)
BACKDROP_HIGH = (0.1, 0.16, 0.26)  # the wall's top colour
CAMERA_EYE = (0.0, -4.2, 1.3)
CAMERA_TARGET = (0.0, 0.0, 0.38)
CAMERA_FOV_DEG = 30.0

# (radius, z) profiles, bottom to top (the outside on the right)
VASE_BASE = [(0.0, 0.0), (0.24, 0.0)]
VASE_SIDE = [(0.24, 0.0), (0.3, 0.12), (0.32, 0.3), (0.26, 0.55), (0.14, 0.72), (0.12, 0.86), (0.15, 0.92)]
VASE_LIP = [(0.15, 0.92), (0.12, 0.92), (0.0, 0.92)]


def _drop_profile(radius=0.3, height=0.62, points=24):
    """A closed drop, pole to pole: round at the bottom, pointed at the top."""
    t = np.linspace(0.0, np.pi, points)
    r = radius * np.sin(t) * (1.0 - 0.35 * (1.0 - np.cos(t)) / 2.0)
    z = height * (1.0 - np.cos(t)) / 2.0
    r[0] = r[-1] = 0.0
    return np.stack([r, z], axis=1)


def _cyclorama():
    """The backdrop's profile in (y, z), front to back, extruded along x (normal up / toward -y)."""
    bend = np.linspace(0.0, 0.5 * np.pi, 12)
    yz = np.concatenate([[(-2.5, 0.0), (0.0, 0.0)],
                         np.stack([1.0 + np.sin(bend), 1.0 - np.cos(bend)], axis=1),
                         [(2.0, 2.0), (2.0, 3.0)]])
    x = np.linspace(-3.0, 3.0, 2)
    pts = np.stack([np.broadcast_to(x, (len(yz), 2)), np.repeat(yz[:, :1], 2, axis=1),
                    np.repeat(yz[:, 1:], 2, axis=1)], axis=-1)
    return shapes.grid(pts)


def _backdrop_material():
    mat = common.principled("Backdrop", BACKDROP_LOW, roughness=0.6, specular_ior_level=0.3)
    tree = mat.node_tree
    coords = tree.nodes.new("ShaderNodeTexCoord")
    coords.location = (-900, 0)
    split = tree.nodes.new("ShaderNodeSeparateXYZ")
    split.location = (-700, 0)
    ramp = tree.nodes.new("ShaderNodeValToRGB")
    ramp.location = (-500, 0)
    ramp.color_ramp.interpolation = "EASE"
    ramp.color_ramp.elements[0].position = 0.05
    ramp.color_ramp.elements[0].color = (0.0, 0.0, 0.0, 1.0)
    ramp.color_ramp.elements[1].position = 0.8
    ramp.color_ramp.elements[1].color = (1.0, 1.0, 1.0, 1.0)
    mix = tree.nodes.new("ShaderNodeMix")
    mix.location = (-250, 0)
    mix.data_type = "RGBA"
    mix.blend_type = "MIX"
    common.input_socket(mix, "A_Color").default_value = BACKDROP_LOW + (1.0,)
    common.input_socket(mix, "B_Color").default_value = BACKDROP_HIGH + (1.0,)
    tree.links.new(coords.outputs["Generated"], split.inputs["Vector"])
    tree.links.new(split.outputs["Z"], ramp.inputs["Fac"])
    tree.links.new(ramp.outputs["Color"], common.input_socket(mix, "Factor_Float"))
    tree.links.new(common.output_socket(mix, "Result_Color"), common.bsdf_of(mat).inputs["Base Color"])
    return mat


def _metal_material():
    mat = common.principled("Brushed Metal", (0.91, 0.78, 0.55), roughness=0.25, metallic=1.0,
                            specular_ior_level=0.5)
    rough = common.packed_image("Brushed Roughness", textures.brushed_roughness(), non_color=True)
    common.image_node(mat, rough, to=common.bsdf_of(mat).inputs["Roughness"])
    return mat


def _rubber_material():
    mat = common.shader_material("Rubber", "ShaderNodeBsdfDiffuse")
    colour = (0.05, 0.05, 0.052, 1.0)
    common.bsdf_of(mat).inputs["Color"].default_value = colour
    mat.diffuse_color = colour
    height = common.packed_image("Tread Height", textures.tread(), non_color=True)
    common.bump_mapped(mat, height, strength=1.0, distance=0.01)
    return mat


def build(resolution=(512, 512), hdri=HDRI):
    """Build the scene (the file is reset first) and return it."""
    scene = common.reset()
    common.set_render_settings(scene, resolution=resolution)
    common.shape_object("Backdrop", _cyclorama(), _backdrop_material(), smooth=True)
    vase = shapes.merge(shapes.revolve(VASE_BASE, 64), shapes.revolve(VASE_SIDE, 64),
                        shapes.revolve(VASE_LIP, 64))
    common.shape_object("Vase", shapes.transformed(vase, offset=(-0.75, 0.15, 0.0)), _metal_material(),
                        smooth=True)
    drop = shapes.revolve(_drop_profile(), 48)
    common.shape_object("Drop", shapes.transformed(drop, offset=(0.05, -0.25, 0.0)), common.glass("Glass"),
                        smooth=True)
    tyre = shapes.torus(0.28, 0.12, 64, 24, uv_scale=(3.0, 1.0))
    common.shape_object("Tyre", shapes.transformed(tyre, offset=(0.85, 0.2, 0.12)), _rubber_material(),
                        smooth=True)
    common.set_world_hdri(scene, hdri, strength=HDRI_STRENGTH, rotation_z_deg=HDRI_ROTATION_DEG)
    common.camera("Camera", CAMERA_EYE, CAMERA_TARGET, fov_deg=CAMERA_FOV_DEG)
    scene["ilv_scene_name"] = "product_shot"
    return scene


if __name__ == "__main__":
    common.main(build, description=__doc__)
