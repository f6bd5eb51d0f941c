"""The RenderEngine: a thin class that forwards to the session code (as Cycles' addon does)."""
from __future__ import annotations

import bpy

from . import final_render
from .viewport import ViewportController


class ILVPreviewRenderEngine(bpy.types.RenderEngine):
    bl_idname = "ILV_PREVIEW"
    bl_label = "ILV Preview"
    bl_use_preview = False
    bl_use_postprocess = True
    bl_use_shading_nodes_custom = False  # edit materials with Blender's shader nodes (Principled BSDF ...)
    # F12 and ``blender -b`` need no GPU: with True Blender asks for a GPU context around render(),
    # and aborts on a render-farm worker without GPU libraries (no libEGL). view_draw always has one.
    bl_use_gpu_context = False

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.viewport = None

    def __del__(self):
        try:
            viewport = getattr(self, "viewport", None)
        except ReferenceError:  # Blender freed the struct first (a traceback kept this object): nothing to read
            return
        if viewport is not None:
            viewport.free()

    def render(self, depsgraph):
        final_render.render_final(self, depsgraph)

    # Viewport "Rendered" mode: view_update reads what changed (main thread), view_draw only draws.
    def view_update(self, context, depsgraph):
        if self.viewport is None:
            self.viewport = ViewportController()
        try:
            self.viewport.view_update(self, context, depsgraph)
        except Exception as exc:  # never a traceback into the user's session
            self.report({"ERROR"}, f"ILV Preview: viewport update failed: {exc}")

    def view_draw(self, context, depsgraph):
        if self.viewport is None:
            return
        try:
            self.viewport.view_draw(self, context, depsgraph)
        except Exception as exc:  # noqa: BLE001
            self.update_stats("", f"ILV Preview | draw failed: {exc}")

    def update_render_passes(self, scene=None, renderlayer=None):
        final_render.register_passes(self, scene, renderlayer)


def get_panels():
    """Blender's own panels that make sense for this engine (dimensions, output, colour management ...).

    Those are the panels whose COMPAT_ENGINES hold BLENDER_RENDER. None of them draws the render
    threads (Cycles and EEVEE draw their own Performance panels), so ``ui.py`` draws
    Performance > Threads from ``scene.render``, the setting the core's thread count comes from."""
    exclude = {"VIEWLAYER_PT_filter", "VIEWLAYER_PT_layer_passes", "RENDER_PT_eevee_performance"}
    panels = []
    for panel in bpy.types.Panel.__subclasses__():
        engines = getattr(panel, "COMPAT_ENGINES", None)
        if engines is not None and "BLENDER_RENDER" in engines and panel.__name__ not in exclude:
            panels.append(panel)
    return panels


def register():
    bpy.utils.register_class(ILVPreviewRenderEngine)
    for panel in get_panels():
        panel.COMPAT_ENGINES.add(ILVPreviewRenderEngine.bl_idname)


def unregister():
    from .viewport import stop_redraw_timer  # noqa: PLC0415

    stop_redraw_timer()
    for panel in get_panels():
        panel.COMPAT_ENGINES.discard(ILVPreviewRenderEngine.bl_idname)
    bpy.utils.unregister_class(ILVPreviewRenderEngine)
