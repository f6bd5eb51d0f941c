"""The RenderEngine through Blender's own render operator, and the F12 session with a stand-in engine."""
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from ilv_engine.blender import final_render
from ilv_engine.imageio import read_exr, read_rgb
from ilv_engine.metrics import relmse
from ilv_engine.blender.reference import render_cycles

import sample_scenes
from blender_util import StandInEngine, fast_settings as _fast, render_with_engine as _render_with_engine


def test_engine_is_registered(addon, factory):
    bpy = factory
    engines = {getattr(cls, "bl_idname", None) for cls in bpy.types.RenderEngine.__subclasses__()}
    assert "ILV_PREVIEW" in engines
    assert hasattr(bpy.types.Scene, "ilv_preview")
    assert "ILV_PREVIEW" in bpy.types.RENDER_PT_format.COMPAT_ENGINES


@pytest.mark.parametrize("method", ["RT", "ILV"])
def test_f12_matches_cycles_at_low_resolution(addon, factory, tmp_path, method):
    bpy = factory
    scene = _fast(sample_scenes.build("cornell_box_1", resolution=(32, 32)), m=8, n=16, samples=4)
    scene.ilv_preview.method = method
    ours = read_rgb(_render_with_engine(bpy, scene, tmp_path / "ilv.exr"))
    scene = sample_scenes.build("cornell_box_1", resolution=(32, 32))
    render_cycles(scene, tmp_path / "cycles.exr", samples=256)
    ref = read_rgb(tmp_path / "cycles.exr")
    assert ours.shape == (32, 32, 3) and np.isfinite(ours).all()
    assert ours.mean() == pytest.approx(ref.mean(), rel=0.05)
    assert relmse(ours, ref) < 0.08


def test_f12_writes_component_passes_that_add_up(addon, factory, tmp_path):
    bpy = factory
    scene = _fast(sample_scenes.build("cornell_box_2", resolution=(16, 16)))
    path = _render_with_engine(bpy, scene, tmp_path / "layers.exr", multilayer=True)
    ch = read_exr(path)
    layer = scene.view_layers[0].name
    names = final_render.pass_names()
    for name in names:
        assert f"{layer}.{name}.R" in ch, sorted(ch)[:20]
    combined = np.stack([ch[f"{layer}.Combined.{c}"] for c in "RGB"], -1)
    total = sum(np.stack([ch[f"{layer}.{n}.{c}"] for c in "RGB"], -1) for n in names)
    assert np.allclose(combined, total, atol=1e-4)
    direct = ch[f"{layer}.{names[2]}.R"]
    assert direct.mean() > 0.01


def test_f12_diagnostic_passes(addon, factory, tmp_path):
    bpy = factory
    scene = _fast(sample_scenes.build("cornell_box_1", resolution=(16, 16)))
    scene.ilv_preview.method = "ILV"
    scene.ilv_preview.diagnostics = True
    ch = read_exr(_render_with_engine(bpy, scene, tmp_path / "diag.exr", multilayer=True))
    layer = scene.view_layers[0].name
    weight = [k for k in ch if k.startswith(f"{layer}.ILV Weight.")]
    records = [k for k in ch if k.startswith(f"{layer}.ILV Records.")]
    assert weight and records, sorted(ch)
    w = ch[weight[0]]
    assert 0 < w.mean() <= 1 and w.max() <= 1
    assert ch[records[0]].max() == 1.0


def test_final_render_reports_progress_and_answers_cancel(addon, factory):
    bpy = factory
    scene = _fast(sample_scenes.build("cornell_box_1", resolution=(128, 128)), m=16, n=32, samples=4)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    engine = StandInEngine(cancel_after=0.3)
    final_render.render_final(engine, depsgraph)
    returned = time.perf_counter()
    assert engine.cancel_seen_at is not None
    # the render stops promptly once Blender asks (the figure is 0.5 s; loaded CI gets slack)
    assert returned - engine.cancel_seen_at < 1.5
    assert any("cancel" in m for _, m in engine.reports)
    # a full, small render: progress reaches 1 and the image is written once
    scene = _fast(sample_scenes.build("cornell_box_1", resolution=(24, 24)))
    engine = StandInEngine()
    final_render.render_final(engine, bpy.context.evaluated_depsgraph_get())
    assert engine.progress and engine.progress[-1] == pytest.approx(1.0)
    assert len(engine.results) == 1
    rgba = engine.results[0].layers[0].passes["Combined"].rect
    assert rgba.shape == (24 * 24, 4) and rgba[:, :3].mean() > 0.05 and np.all(rgba[:, 3] == 1)


def test_final_render_without_camera_reports_and_writes_black(addon, factory):
    bpy = factory
    scene = sample_scenes.build("cornell_box_1", resolution=(8, 8))
    scene.camera = None
    engine = StandInEngine()
    final_render.render_final(engine, bpy.context.evaluated_depsgraph_get())
    assert any("camera" in m for _, m in engine.reports)
    assert engine.results and engine.results[0].layers[0].passes["Combined"].rect[:, :3].max() == 0


def test_second_f12_after_a_camera_move_reuses_the_ilv_cache(addon, factory):
    bpy = factory
    scene = _fast(sample_scenes.build("cornell_box_1", resolution=(24, 24)))
    scene.ilv_preview.method = "ILV"
    final_render._LAST_CACHE["cache"] = None
    final_render.render_final(StandInEngine(), bpy.context.evaluated_depsgraph_get())
    cache = final_render._LAST_CACHE["cache"]
    first = cache.stats["records_created"]
    assert first > 0
    scene.camera.location.x += 0.05  # only the camera moves
    final_render.render_final(StandInEngine(), bpy.context.evaluated_depsgraph_get())
    assert final_render._LAST_CACHE["cache"] is cache
    assert cache.stats["records_created"] - first < 0.25 * first
    # a material edit changes the scene: a new cache
    bpy.data.materials["White"].node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (0.5, 0.5,
                                                                                                      0.5, 1)
    final_render.render_final(StandInEngine(), bpy.context.evaluated_depsgraph_get())
    assert final_render._LAST_CACHE["cache"] is not cache


# F12 in a separate process (``blender -b`` as a Python module): the extension registered from the
# repository, Cornell Box 1 at 8 x 8 rendered through ``bpy.ops.render.render`` into an EXR.
# argv: repository root, output path, and whether to force ``bl_use_gpu_context = True``.
_F12_SCRIPT = """
import importlib, importlib.util, os, sys
root, out, force_gpu = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
sys.path.insert(0, root)
import bpy
name = "ilv_preview_f12"
spec = importlib.util.spec_from_file_location(name, os.path.join(root, "__init__.py"),
                                              submodule_search_locations=[root])
module = importlib.util.module_from_spec(spec)
sys.modules[name] = module
spec.loader.exec_module(module)
if force_gpu:
    importlib.import_module(name + ".ilv_engine.blender.engine").ILVPreviewRenderEngine.bl_use_gpu_context = True
module.register()
import sample_scenes
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = sample_scenes.build("cornell_box_1", resolution=(8, 8))
p = scene.ilv_preview
p.gather_m, p.gather_n, p.pixel_samples, p.light_samples = 4, 8, 1, 1
scene.render.engine = "ILV_PREVIEW"
scene.render.filepath = out
scene.render.use_file_extension = False
scene.render.image_settings.file_format = "OPEN_EXR"
bpy.ops.render.render(write_still=True)
module.unregister()
"""


def test_f12_renders_where_no_gpu_context_can_be_made(tmp_path):
    """``blender -b`` F12 on a machine without a usable EGL: the engine asks for no GPU context
    (``bl_use_gpu_context = False``), so the render runs on the CPU and writes its image.

    No EGL vendor (``__EGL_VENDOR_LIBRARY_FILENAMES`` naming a missing file, no X display) makes
    GPU context creation fail here; with the flag forced on, Blender aborts in that environment
    (libepoxy: "Couldn't find current GLX or EGL context", SIGABRT), which shows the
    environment does deny the context."""
    from ilv_engine.blender.engine import ILVPreviewRenderEngine

    assert ILVPreviewRenderEngine.bl_use_gpu_context is False
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["__EGL_VENDOR_LIBRARY_FILENAMES"] = str(tmp_path / "no-egl-vendor.json")

    def f12(out, force_gpu):
        return subprocess.run([sys.executable, "-c", _F12_SCRIPT, root, str(out), "1" if force_gpu else "0"],
                              env=env, capture_output=True, text=True, timeout=300)

    res = f12(tmp_path / "f12.exr", False)
    assert res.returncode == 0, res.stderr[-3000:]
    img = read_rgb(tmp_path / "f12.exr")
    assert img.shape == (8, 8, 3) and np.isfinite(img).all() and img.mean() > 0.05
    # the control: the same render asking for a GPU context cannot run here
    res = f12(tmp_path / "gpu.exr", True)
    assert res.returncode != 0 and not (tmp_path / "gpu.exr").exists(), res.stdout[-2000:]


def test_a_files_viewport_pixel_size_and_denoise_switches_survive_a_save_and_load(addon, factory, tmp_path):
    """The viewport Pixel Size was an IntProperty (1-16): a file stores the number, which the enum's
    items carry (issue 14), so an old file's 4 reads back as 4x; Automatic and the denoise switches are
    saved as set."""
    bpy = factory
    properties = sys.modules[f"{addon.__name__}.ilv_engine.blender.properties"]
    path = str(tmp_path / "pixel_size.blend")
    scene = sample_scenes.build("cornell_box_1", resolution=(16, 16))
    scene.ilv_preview["viewport_pixel_size"] = 4  # what the old IntProperty wrote
    scene.ilv_preview.use_preview_denoising = True
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=path)
    props = bpy.context.scene.ilv_preview
    assert props.viewport_pixel_size == "4" and properties.viewport_pixel_size(props) == 4
    assert (props.use_denoising, props.use_preview_denoising) == (False, True)
    props.viewport_pixel_size = "AUTO"
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    assert bpy.context.scene.ilv_preview.viewport_pixel_size == "AUTO"
