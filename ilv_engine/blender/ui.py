"""Render properties panels (shown when ILV Preview is the render engine)."""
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
        col = layout.column(align=True)
        col.prop(props, "pixel_samples")
        col.prop(props, "light_samples")
        col = layout.column(align=True, heading="Hemisphere Gather")
        col.prop(props, "gather_m")
        col.prop(props, "gather_n")
        layout.prop(props, "seed")


class ILVPREVIEW_PT_light_vectors(ILVPreviewPanel, bpy.types.Panel):
    bl_label = "Indirect Light Vectors"

    def draw(self, context):
        layout, props = self.begin(context)
        layout.prop(props, "method")
        col = layout.column(align=True)
        col.active = props.method == "ILV"
        col.prop(props, "record_gather_m")
        col.prop(props, "record_gather_n")
        col = layout.column(align=True)
        col.active = props.method == "ILV"
        col.prop(props, "irradiance_change")
        col.prop(props, "s_curv")
        col.prop(props, "s_dir")
        col.prop(props, "min_records")
        col = layout.column(align=True)
        col.active = props.method == "ILV"
        col.prop(props, "min_radius_pixels")
        col.prop(props, "max_radius_pixels")
        col.prop(props, "seed_fraction")
        layout.prop(props, "diagnostics")


class ILVPREVIEW_PT_viewport(ILVPreviewPanel, bpy.types.Panel):
    bl_label = "Viewport"

    def draw(self, context):
        layout, props = self.begin(context)
        layout.prop(props, "viewport_budget")
        if props.viewport_budget == "FRACTION":
            layout.prop(props, "viewport_fraction")
        else:
            layout.prop(props, "viewport_budget_ms")
        layout.prop(props, "viewport_pixel_size")
        layout.prop(props, "viewport_pause")
        layout.prop(props, "viewport_overlay")
        row = layout.row(align=True)
        row.operator("ilv_preview.clear_caches", icon="TRASH")
        row.operator("ilv_preview.compare_cycles", icon="IMAGE_DATA")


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


classes = (ILVPREVIEW_PT_sampling, ILVPREVIEW_PT_light_vectors, ILVPREVIEW_PT_viewport, ILVPREVIEW_PT_light_paths)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
