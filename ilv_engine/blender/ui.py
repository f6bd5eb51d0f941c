"""Render properties panels (shown when ILV Preview is the render engine), laid out as Cycles' are.

* Sampling: Method, Quality (Draft / Preview / Final, Custom once edited), Samples, Light Samples;
  * Render: Denoise, OpenImageDenoise on F12 (``use_denoising``), where Cycles has it;
  * Viewport: the render cache's budget, pixel size (Automatic: Blender's interface pixel size, as
    Cycles' Viewport Pixel Size), overlay, pause, edge and change priority, Denoise (OpenImageDenoise
    on a still view, ``use_preview_denoising``) and the operators; both Denoise checkboxes are greyed
    with the reason below them where the library is missing (``denoise.get_denoiser()``);
  * Light Vectors (closed): the record gather and the criteria of section 4.2;
    * Stability (closed): the irradiance cache's mitigations (neighbour clamping, extrapolation clamp,
      leak guard, record refresh);
  * Advanced (closed): the pixel gather, the seed, the diagnostic passes;
* Light Paths (closed): bounce limits, with Cycles' names;
* Performance (closed) > Threads: Blender's own ``scene.render`` threads, which the core uses
  (Blender has no Threads panel for engines that take BLENDER_RENDER's panels: Cycles draws its own).

Every label is the property's name (or a short text where Cycles has one), so it fits Blender's default
properties width; the tooltips say what the paper calls each setting.
"""
from __future__ import annotations

import bpy

ENGINE = "ILV_PREVIEW"


class ILVPreviewPanel:
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"
    COMPAT_ENGINES = {ENGINE}

    @classmethod
    def poll(cls, context):
        return context.engine in cls.COMPAT_ENGINES

    def begin(self, context):
        """Blender's property-split layout; returns (layout, the scene's ILV Preview settings)."""
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        return layout, context.scene.ilv_preview


class ILVPREVIEW_PT_sampling(ILVPreviewPanel, bpy.types.Panel):
    bl_label = "Sampling"

    def draw(self, context):
        layout, props = self.begin(context)
        layout.prop(props, "method")
        layout.prop(props, "quality")
        col = layout.column(align=True)
        col.prop(props, "pixel_samples")
        col.prop(props, "light_samples")


def denoiser_status():
    """(available, reason) of OpenImageDenoise (``denoise.get_denoiser()``): the reason is one line,
    None when it is available. Never raises into a panel's draw: a denoiser module that cannot be
    imported or loaded is a reason too."""
    try:
        from ..denoise import get_denoiser  # noqa: PLC0415  (lazy: it finds and loads the library)

        denoiser = get_denoiser()
        available = bool(denoiser.available)
        return available, None if available else (denoiser.message or "OpenImageDenoise is not available")
    except Exception as exc:  # noqa: BLE001
        return False, f"OpenImageDenoise is not available ({type(exc).__name__}: {exc})"


def draw_denoise(layout, props, switch):
    """The Denoise checkbox (``switch``: ``use_denoising`` or ``use_preview_denoising``), greyed with
    the reason below it where OpenImageDenoise is missing (a file that has it on renders undenoised)."""
    available, reason = denoiser_status()
    col = layout.column()
    col.active = available
    col.prop(props, switch)
    if not available:
        col.label(text="Not available: " + reason, icon="ERROR")


class ILVPREVIEW_PT_sampling_render(ILVPreviewPanel, bpy.types.Panel):
    bl_label = "Render"
    bl_parent_id = "ILVPREVIEW_PT_sampling"

    def draw(self, context):
        layout, props = self.begin(context)
        draw_denoise(layout, props, "use_denoising")


class ILVPREVIEW_PT_viewport(ILVPreviewPanel, bpy.types.Panel):
    bl_label = "Viewport"
    bl_parent_id = "ILVPREVIEW_PT_sampling"

    def draw(self, context):
        layout, props = self.begin(context)
        col = layout.column()
        col.prop(props, "viewport_budget")
        col.prop(props, "viewport_fraction" if props.viewport_budget == "FRACTION" else "viewport_budget_ms")
        col.prop(props, "viewport_pixel_size")
        col.prop(props, "viewport_overlay")
        col.prop(props, "viewport_pause")
        col = layout.column(align=True)
        col.prop(props, "priority_edges")
        col.prop(props, "priority_change")
        draw_denoise(layout, props, "use_preview_denoising")
        row = layout.row(align=True)
        row.operator("ilv_preview.clear_caches", icon="TRASH")
        row.operator("ilv_preview.compare_cycles", icon="IMAGE_DATA")


class ILVPREVIEW_PT_light_vectors(ILVPreviewPanel, bpy.types.Panel):
    bl_label = "Light Vectors"
    bl_parent_id = "ILVPREVIEW_PT_sampling"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout, props = self.begin(context)
        layout.active = props.method == "ILV"
        col = layout.column(align=True)
        col.prop(props, "record_gather_m")
        col.prop(props, "record_gather_n")
        col = layout.column(align=True)
        col.prop(props, "irradiance_change")
        col.prop(props, "s_curv")
        col.prop(props, "s_dir")
        col.prop(props, "min_records")
        col = layout.column(align=True)
        col.prop(props, "min_radius_pixels")
        col.prop(props, "max_radius_pixels")
        col.prop(props, "seed_fraction")


class ILVPREVIEW_PT_stability(ILVPreviewPanel, bpy.types.Panel):
    bl_label = "Stability"
    bl_parent_id = "ILVPREVIEW_PT_light_vectors"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout, props = self.begin(context)
        layout.active = props.method == "ILV"
        col = layout.column(align=True)
        col.prop(props, "neighbour_clamping")
        col.prop(props, "clamp_extrapolation")
        col.prop(props, "leak_guard")
        col = layout.column(align=True)
        col.prop(props, "refresh_age")
        sub = col.column(align=True)
        sub.active = props.refresh_age > 0
        sub.prop(props, "refresh_per_frame")


class ILVPREVIEW_PT_advanced(ILVPreviewPanel, bpy.types.Panel):
    bl_label = "Advanced"
    bl_parent_id = "ILVPREVIEW_PT_sampling"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout, props = self.begin(context)
        col = layout.column(align=True)
        col.prop(props, "gather_m")
        col.prop(props, "gather_n")
        layout.prop(props, "seed")
        layout.prop(props, "diagnostics")


class ILVPREVIEW_PT_light_paths(ILVPreviewPanel, bpy.types.Panel):
    bl_label = "Light Paths"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout, props = self.begin(context)
        col = layout.column(align=True)
        col.prop(props, "max_bounces", text="Total")
        col.prop(props, "diffuse_bounces", text="Diffuse")
        col.prop(props, "glossy_bounces", text="Mirror")
        col.prop(props, "transmission_bounces", text="Transmission")
        col = layout.column(align=True)
        col.label(text="Caustics")
        col.prop(props, "caustic_photons", text="Photons")


class ILVPREVIEW_PT_performance(ILVPreviewPanel, bpy.types.Panel):
    bl_label = "Performance"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        pass


class ILVPREVIEW_PT_performance_threads(ILVPreviewPanel, bpy.types.Panel):
    bl_label = "Threads"
    bl_parent_id = "ILVPREVIEW_PT_performance"

    def draw(self, context):
        layout, _props = self.begin(context)
        render = context.scene.render
        col = layout.column()
        col.prop(render, "threads_mode", text="Mode")
        sub = col.column(align=True)
        sub.enabled = render.threads_mode == "FIXED"
        sub.prop(render, "threads")


# parents before their sub-panels (Blender registers a sub-panel only after its parent)
classes = (ILVPREVIEW_PT_sampling, ILVPREVIEW_PT_sampling_render, ILVPREVIEW_PT_viewport, ILVPREVIEW_PT_light_vectors,
           ILVPREVIEW_PT_stability,
           ILVPREVIEW_PT_advanced, ILVPREVIEW_PT_light_paths, ILVPREVIEW_PT_performance, ILVPREVIEW_PT_performance_threads)

register, unregister = bpy.utils.register_classes_factory(classes)
