"""The operators: clear caches, compare with Cycles (figures and images, the user's scene unchanged)."""
import sys

import numpy as np
import pytest

import sample_scenes
from blender_util import StandInOperator


def test_clear_caches_forgets_the_last_render(addon, factory):
    bpy = factory
    final_render = sys.modules[addon.__name__ + ".ilv_engine.blender.final_render"]
    final_render._LAST_CACHE["cache"] = object()
    assert bpy.ops.ilv_preview.clear_caches() == {"FINISHED"}
    assert final_render._LAST_CACHE["cache"] is None


def test_compare_with_cycles_reports_figures_and_leaves_the_scene_alone(addon, factory):
    bpy = factory
    scene = sample_scenes.build("cornell_box_1", resolution=(64, 64))
    p = scene.ilv_preview
    p.gather_m, p.gather_n, p.pixel_samples, p.light_samples = 4, 8, 2, 2
    p.record_gather_m, p.record_gather_n = 8, 16
    scene.render.engine = "ILV_PREVIEW"
    before = (scene.render.engine, scene.render.resolution_x, scene.render.resolution_percentage,
              scene.cycles.samples, len(bpy.data.scenes), scene.render.filepath)
    operators = sys.modules[addon.__name__ + ".operators"]
    figures = operators.compare_with_cycles(bpy.context, samples=16, percentage=50)
    assert (figures["width"], figures["height"]) == (32, 32)
    # measured: relMSE 0.118 (against Cycles' 16 noisy samples), mean ratio 0.966; a render with
    # one diffuse bounce too few gives 0.900
    assert 0.0 < figures["relmse"] < 0.24 and 0.93 < figures["mean_ratio"] < 1.07
    assert figures["cycles_seconds"] > 0 and figures["ilv_seconds"] > 0
    for name in ("ILV Compare: ILV Preview", "ILV Compare: Cycles", "ILV Compare: relMSE"):
        img = bpy.data.images[name]
        assert tuple(img.size) == (32, 32)
        px = np.empty(32 * 32 * 4, np.float32)
        img.pixels.foreach_get(px)
        assert np.isfinite(px).all() and px.reshape(-1, 4)[:, :3].max() > 0
    after = (scene.render.engine, scene.render.resolution_x, scene.render.resolution_percentage,
             scene.cycles.samples, len(bpy.data.scenes), scene.render.filepath)
    assert after == before
    # the operator itself
    assert bpy.ops.ilv_preview.compare_cycles(samples=4, percentage=25) == {"FINISHED"}


def test_compare_with_cycles_in_a_scene_without_a_camera_reports_instead_of_raising(addon, factory):
    bpy = factory
    scene = sample_scenes.build("cornell_box_1", resolution=(16, 16))
    for obj in [o for o in scene.objects if o.type == "CAMERA"]:
        bpy.data.objects.remove(obj)
    assert scene.camera is None and not any(o.type == "CAMERA" for o in bpy.data.objects)
    operators = sys.modules[addon.__name__ + ".operators"]
    # not offered (the button is greyed out) ...
    assert not bpy.ops.ilv_preview.compare_cycles.poll()
    with pytest.raises(RuntimeError, match="poll"):
        bpy.ops.ilv_preview.compare_cycles(samples=4, percentage=25)
    with pytest.raises(ValueError, match="no camera"):
        operators.compare_with_cycles(bpy.context, samples=4, percentage=25)

    # ... and run anyway (another add-on's script calling execute): a report, never a traceback
    op = StandInOperator(samples=4)
    assert operators.ILVPREVIEW_OT_compare_cycles.execute(op, bpy.context) == {"CANCELLED"}
    assert len(op.reports) == 1 and op.reports[0][0] == {"ERROR"} and "no camera" in op.reports[0][1]
    assert not any(name.startswith("ILV Compare:") for name in bpy.data.images.keys())
