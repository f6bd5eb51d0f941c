"""Operators of ILV Preview: clear the caches, and compare the engine with Cycles on this scene."""
from __future__ import annotations

import os
import tempfile
import time

import bpy
import numpy as np

from ..ilv_engine.blender import final_render
from ..ilv_engine.worker import clear_viewport_caches


class ILVPREVIEW_OT_clear_caches(bpy.types.Operator):
    """Forget the ILV records and render-cache points of the viewports and of the last F12 render"""

    bl_idname = "ilv_preview.clear_caches"
    bl_label = "Clear Caches"
    bl_options = {"REGISTER"}

    def execute(self, context):
        viewports = clear_viewport_caches()
        had = final_render.free_last_cache()
        self.report({"INFO"}, f"ILV Preview: caches cleared ({viewports} viewport(s)"
                              f"{', the last render' if had else ''})")
        for area in getattr(context.screen, "areas", ()):
            if area.type == "VIEW_3D":
                area.tag_redraw()
        return {"FINISHED"}


def _to_image(name, rgb):
    """A float image datablock named ``name`` holding ``rgb`` (top-down rows), replaced if it exists.

    It is runtime data (``ID.is_runtime_data``): shown in the Image Editor during this session and
    never written to the .blend, even when an editor shows it."""
    h, w = rgb.shape[:2]
    img = bpy.data.images.get(name)
    if img is not None and (img.size[0] != w or img.size[1] != h or not img.is_float):
        bpy.data.images.remove(img)
        img = None
    if img is None:
        img = bpy.data.images.new(name, w, h, alpha=True, float_buffer=True)
    img.is_runtime_data = True
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., :3] = rgb
    img.pixels.foreach_set(np.ascontiguousarray(rgba[::-1]).ravel())
    img.update()
    return img


def compare_with_cycles(context, samples=64, percentage=25, use_denoising=False):
    """Render the scene camera with ILV Preview and with Cycles at a reduced size; figures and images.

    The user's data is left as it was: Cycles renders a temporary copy of the scene (sharing its
    objects), removed afterwards with the images that render made (Render Result, Viewer Node); the
    three "ILV Compare: ..." images are runtime data, never saved with the file (:func:`_to_image`).
    Returns a dict of figures.
    """
    from ..ilv_engine.blender.export import camera_from_object, export_scene, render_resolution
    from ..ilv_engine.imageio import read_rgb
    from ..ilv_engine.integrator import RenderContext
    from ..ilv_engine.methods import render
    from ..ilv_engine.metrics import RELMSE_EPS, relmse
    from ..ilv_engine.blender.properties import ilv_settings_from_properties, settings_from_properties
    from ..ilv_engine.blender.reference import render_cycles
    from ..ilv_engine.render_cache.overlays import false_colour

    scene = context.scene
    if scene.camera is None:
        raise ValueError("the scene has no camera")
    depsgraph = context.evaluated_depsgraph_get()
    model = export_scene(depsgraph, camera=False)
    w, h = render_resolution(scene)
    w, h = max(1, w * percentage // 100), max(1, h * percentage // 100)
    model.camera = camera_from_object(scene.camera.evaluated_get(depsgraph), depsgraph, w, h).relative_to(model.origin)
    props = scene.ilv_preview
    st, ilv = settings_from_properties(props), ilv_settings_from_properties(props)
    method = props.method.lower()
    t0 = time.perf_counter()
    result, _ = render(RenderContext.build(model), model.camera, st, method, ilv_settings=ilv)
    ours_s = time.perf_counter() - t0
    ours = result.combined

    images_before = {img.as_pointer() for img in bpy.data.images}
    copy = scene.copy()  # shares the objects; render settings are its own
    try:
        copy.render.resolution_x, copy.render.resolution_y = w, h
        copy.render.resolution_percentage = 100
        with tempfile.TemporaryDirectory(prefix="ilv-compare-") as tmp:
            path = os.path.join(tmp, "cycles.exr")
            stats = render_cycles(copy, path, samples=samples, denoise=use_denoising)
            ref = read_rgb(path)
    finally:
        bpy.data.scenes.remove(copy)
        for img in [img for img in bpy.data.images if img.as_pointer() not in images_before]:
            bpy.data.images.remove(img)
    figures = {"width": w, "height": h, "method": method, "ilv_seconds": ours_s,
               "cycles_samples": samples, "cycles_denoise": use_denoising, "cycles_seconds": stats["seconds"],
               "relmse": relmse(ours, ref), "relmse_eps": RELMSE_EPS,
               "mean_ratio": float(ours.mean() / max(ref.mean(), 1e-12))}
    try:  # HDR-FLIP where the development package is installed (not bundled with the extension)
        from ..ilv_engine.metrics import hdr_flip

        figures["flip"] = hdr_flip(ours, ref)
    except ImportError:
        pass
    err = ((ours - ref) ** 2 / (ref * ref + RELMSE_EPS)).mean(axis=-1)
    _to_image("ILV Compare: ILV Preview", ours)
    _to_image("ILV Compare: Cycles", ref)
    _to_image("ILV Compare: relMSE", false_colour((np.log10(np.maximum(err, 1e-6)) + 6.0) / 6.0))
    return figures


class ILVPREVIEW_OT_compare_cycles(bpy.types.Operator):
    """Render the scene camera with ILV Preview and with Cycles (CPU) at a reduced size and compare:
    relMSE, mean ratio and times in the report; the two images and a relMSE image (log scale,
    1e-6 dark to 1 bright) as "ILV Compare: ..." images, shown for this session and not saved with
    the file. Blocks until both renders are done"""

    bl_idname = "ilv_preview.compare_cycles"
    bl_label = "Compare with Cycles"
    bl_options = {"REGISTER"}

    samples: bpy.props.IntProperty(name="Cycles Samples", default=64, min=1, max=65536)
    percentage: bpy.props.IntProperty(name="Resolution %", default=25, min=1, max=100, subtype="PERCENTAGE")
    use_denoising: bpy.props.BoolProperty(name="Denoise Cycles", default=False)

    @classmethod
    def poll(cls, context):
        return context.scene is not None and context.scene.camera is not None

    def execute(self, context):
        try:
            f = compare_with_cycles(context, self.samples, self.percentage, self.use_denoising)
        except Exception as exc:  # noqa: BLE001  (a report, never a traceback)
            self.report({"ERROR"}, f"ILV Preview: comparison failed: {type(exc).__name__}: {exc}")
            return {"CANCELLED"}
        flip = f" | HDR-FLIP {f['flip']:.3f}" if "flip" in f else ""
        self.report({"INFO"}, f"ILV Preview ({f['method']}, {f['ilv_seconds']:.1f} s) vs Cycles "
                              f"{f['cycles_samples']} spp ({f['cycles_seconds']:.1f} s) at {f['width']}x{f['height']}: "
                              f"relMSE {f['relmse']:.4f} (eps {f['relmse_eps']}) | mean ratio {f['mean_ratio']:.3f}{flip}")
        return {"FINISHED"}


classes = (ILVPREVIEW_OT_clear_caches, ILVPREVIEW_OT_compare_cycles)

register, unregister = bpy.utils.register_classes_factory(classes)
