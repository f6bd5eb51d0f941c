"""Finding 9 of issue 19: Compare with Cycles must leave the user's .blend as it was.

In-process (``addon`` + ``factory``): a 16 px Cornell box saved to a .blend and opened, as a user's
file; the operator runs on it twice, then the file is saved (a copy) and its datablocks read back.
Headless bpy reports ``bpy.data.is_dirty`` True at all times (even right after a save), so what
is checked is what a dirty flag would lead to: what a save writes, and the scene's settings.
"""
import importlib
import os
import sys

import numpy as np

import sample_scenes
from blender_util import StandInOperator

COLLECTIONS = ("images", "scenes", "objects", "meshes", "materials", "lights", "cameras", "worlds",
               "collections", "node_groups", "textures")
COMPARE_IMAGES = ("ILV Compare: ILV Preview", "ILV Compare: Cycles", "ILV Compare: relMSE")


def _saved_datablocks(bpy, path):
    """Names of the datablocks a .blend holds, per collection."""
    with bpy.data.libraries.load(str(path)) as (src, _dst):
        return {name: sorted(getattr(src, name)) for name in COLLECTIONS}


def _settings(scene):
    """The scene's render, output and Cycles settings (every readable plain property)."""
    out = {}
    for prefix, struct in (("render", scene.render), ("image", scene.render.image_settings),
                           ("cycles", scene.cycles), ("ilv", scene.ilv_preview)):
        for prop in struct.bl_rna.properties:
            if prop.type in ("POINTER", "COLLECTION") or prop.identifier == "rna_type":
                continue
            value = getattr(struct, prop.identifier)
            out[f"{prefix}.{prop.identifier}"] = tuple(value) if hasattr(value, "__len__") and not isinstance(value, str) else value
    return out


def _file_output(bpy, scene, directory):
    """A compositor File Output node writing the render's image into ``directory``."""
    if hasattr(scene, "compositing_node_group"):   # 5.0+
        tree = scene.compositing_node_group = bpy.data.node_groups.new("Compositing", "CompositorNodeTree")
    else:
        scene.use_nodes = True
        tree = scene.node_tree
    layers = tree.nodes.new("CompositorNodeRLayers")
    out = tree.nodes.new("CompositorNodeOutputFile")
    if hasattr(out, "directory"):                  # 5.0+
        out.directory = str(directory) + os.sep
        out.file_name = "compare"
        out.file_output_items.new("RGBA", "Image")
    else:
        out.base_path = str(directory) + os.sep
    tree.links.new(layers.outputs["Image"], out.inputs[0])
    scene.render.use_compositing = True


def test_compare_with_cycles_leaves_the_saved_file_and_the_scene_as_they_were(addon, factory, tmp_path):
    """Finding 9: Compare with Cycles left three images (and a Render Result) in the user's .blend.
    Expected: the "ILV Compare: ..." images are there to look at in this session, again after a
    second run (replaced, no ".001"), and are never saved, even once an Image Editor holds them;
    a save after the operator writes the same datablocks as before it; the scene's render, output,
    Cycles and ILV settings are unchanged; the compositor's File Output nodes write nothing (the
    Cycles render is the engine's own image)."""
    bpy = factory
    scene = sample_scenes.build("cornell_box_1", resolution=(32, 32))
    p = scene.ilv_preview
    p.gather_m, p.gather_n, p.pixel_samples, p.light_samples = 4, 8, 2, 2
    p.record_gather_m, p.record_gather_n = 8, 16
    scene.render.engine = "ILV_PREVIEW"
    outputs = tmp_path / "compositor"
    _file_output(bpy, scene, outputs)
    user_file = tmp_path / "user.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(user_file))
    bpy.ops.wm.open_mainfile(filepath=str(user_file))
    scene = bpy.context.scene
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "before.blend"), copy=True)
    before_file = _saved_datablocks(bpy, tmp_path / "before.blend")
    before_settings = _settings(scene)
    before_images = set(bpy.data.images.keys())

    for _ in range(2):
        assert bpy.ops.ilv_preview.compare_cycles(samples=2, percentage=50) == {"FINISHED"}
    assert set(bpy.data.images.keys()) == before_images | set(COMPARE_IMAGES)
    for name in COMPARE_IMAGES:
        img = bpy.data.images[name]
        assert tuple(img.size) == (16, 16)
        px = np.empty(16 * 16 * 4, np.float32)
        img.pixels.foreach_get(px)
        assert np.isfinite(px).all() and px.reshape(-1, 4)[:, :3].max() > 0
        img.use_fake_user = True   # as an Image Editor showing it holds it
    assert _settings(scene) == before_settings
    assert not outputs.exists() or not os.listdir(outputs)

    saved = tmp_path / "saved.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(saved), copy=True)
    assert _saved_datablocks(bpy, saved) == before_file


def test_compare_with_cycles_that_fails_still_leaves_no_scene_or_image_behind(addon, factory, tmp_path):
    """Finding 9, when the Cycles render fails midway: a report (never a traceback), and neither
    the temporary scene nor an image made on the way is left in the file."""
    bpy = factory
    scene = sample_scenes.build("cornell_box_1", resolution=(16, 16))
    p = scene.ilv_preview
    p.gather_m, p.gather_n, p.pixel_samples, p.light_samples = 4, 8, 2, 2
    operators = sys.modules[addon.__name__ + ".operators"]
    reference = importlib.import_module(addon.__name__ + ".ilv_engine.blender.reference")
    before = {name: sorted(getattr(bpy.data, name).keys()) for name in COLLECTIONS}
    real = reference.render_cycles

    def render_then_fail(copy, path, **kw):
        real(copy, path, **kw)
        raise OSError("disk full")

    reference.render_cycles = render_then_fail
    try:
        op = StandInOperator(samples=2)
        assert operators.ILVPREVIEW_OT_compare_cycles.execute(op, bpy.context) == {"CANCELLED"}
    finally:
        reference.render_cycles = real
    assert len(op.reports) == 1 and "disk full" in op.reports[0][1]
    assert {name: sorted(getattr(bpy.data, name).keys()) for name in COLLECTIONS} == before
