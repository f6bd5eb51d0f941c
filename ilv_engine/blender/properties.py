"""Blender properties: one PropertyGroup registered as ``Scene.ilv_preview`` (as Cycles has ``Scene.cycles``).

The core never reads these: :func:`settings_from_properties` turns them into a
:class:`settings.RenderSettings`.
"""
import os

from ..ilv import Criteria, ILVSettings
from ..settings import RenderSettings

_DEFAULTS = RenderSettings()
_ILV = ILVSettings()
_CRIT = Criteria()


def render_threads(render=None):
    """Blender's render threads (Properties > Render > Performance: auto-detected or fixed;
    ``blender -t N`` sets it too); the machine's cores without a scene."""
    count = getattr(render, "threads", None)
    return max(1, int(count)) if count else max(1, os.cpu_count() or 1)


def settings_from_properties(props, render=None) -> RenderSettings:
    """The core's settings from ``Scene.ilv_preview`` (and the threads of ``Scene.render``)."""
    return RenderSettings(
        pixel_samples=int(props.pixel_samples),
        gather_m=int(props.gather_m),
        gather_n=int(props.gather_n),
        light_samples=int(props.light_samples),
        max_bounces=int(props.max_bounces),
        diffuse_bounces=int(props.diffuse_bounces),
        glossy_bounces=int(props.glossy_bounces),
        transmission_bounces=int(props.transmission_bounces),
        seed=int(props.seed),
        threads=render_threads(render),
    )


def session_settings(scene, viewport=False):
    """(render settings, method, ILV settings) of ``scene``, read anew on every render and viewport
    update so that a change takes effect on the next F12 and the next viewport frame.

    Methods: F12 ``ilv`` or ``rt``; the viewport ``ilv`` or ``rc`` (the render cache alone)."""
    props = scene.ilv_preview
    method = props.method.lower()
    if viewport and method == "rt":
        method = "rc"
    return settings_from_properties(props, scene.render), method, ilv_settings_from_properties(props)


def ilv_settings_from_properties(props) -> ILVSettings:
    return ILVSettings(
        gather_m=int(props.record_gather_m), gather_n=int(props.record_gather_n),
        criteria=Criteria(irradiance_change=float(props.irradiance_change), s_curv=float(props.s_curv),
                          s_dir=float(props.s_dir), min_records=int(props.min_records)),
        min_radius_pixels=float(props.min_radius_pixels), max_radius_pixels=float(props.max_radius_pixels),
        seed_fraction=float(props.seed_fraction),
    )


def _make_classes():
    import bpy  # noqa: PLC0415
    from bpy.props import EnumProperty, FloatProperty, IntProperty  # noqa: PLC0415

    class ILVPreviewSceneSettings(bpy.types.PropertyGroup):
        method: EnumProperty(
            name="Method", default="ILV",
            items=[("ILV", "5D Light Vectors", "Indirect light from the 5D indirect light vector cache: far fewer "
                    "gather rays, interpolation error where records are sparse", 0),
                   ("RT", "Ray Tracing", "Every pixel gathers its own indirect light (the paper's RT): "
                    "slow, the reference", 1)],
            description="How F12 computes indirect light")
        record_gather_m: IntProperty(
            name="Record Zenith Cells", default=_ILV.gather_m, min=2, max=256,
            description="Zenith cells of the gather that creates a light vector record: more makes "
                        "records less noisy (fewer blotches) and each record dearer")
        record_gather_n: IntProperty(
            name="Record Azimuth Cells", default=_ILV.gather_n, min=2, max=512,
            description="Azimuth cells of the gather that creates a light vector record")
        irradiance_change: FloatProperty(
            name="Accuracy (I)", default=_CRIT.irradiance_change, min=0.01, max=10.0,
            description="Largest relative change of irradiance, predicted by a record's gradient, over which "
                        "it may be interpolated: lower is more accurate and creates more records")
        s_curv: FloatProperty(
            name="Normal Threshold (S curv)", default=_CRIT.s_curv, min=0.0, max=0.9999,
            description="Smallest cosine between the normals of a record and a point that uses it: higher "
                        "follows curved surfaces better and creates more records")
        s_dir: FloatProperty(
            name="Direction Threshold (S dir)", default=_CRIT.s_dir, min=0.0, max=0.9999,
            description="Glossy surfaces: smallest cosine between the view directions of a record and of "
                        "its use: higher keeps highlights sharper and creates more records")
        min_records: IntProperty(
            name="Minimum Records", default=_CRIT.min_records, min=1, max=16,
            description="A point with fewer valid records than this gets a record of its own: more "
                        "smooths the interpolation at the cost of more records")
        min_radius_pixels: FloatProperty(
            name="Min Radius (px)", default=_ILV.min_radius_pixels, min=0.25, max=64.0,
            description="Records cover at least this many pixels: larger is faster in corners, blurrier")
        diagnostics: bpy.props.BoolProperty(
            name="Diagnostic Passes", default=False,
            description="Add the passes 'ILV Weight' (the interpolation weight W of each pixel, section 4.4; "
                        "0 where no record is valid) and 'ILV Records' (where the light vector records are)")
        viewport_budget: EnumProperty(
            name="Viewport Budget", default="FRACTION",
            items=[("FRACTION", "Share of Pixels", "Recompute a fixed share of the pixels each frame", 0),
                   ("TIME", "Frame Time", "Recompute as many pixels as fit in a frame-time target", 1)],
            description="How many pixels the render cache recomputes per viewport frame")
        viewport_fraction: FloatProperty(
            name="Pixels per Frame", default=0.08, min=0.001, max=1.0, subtype="FACTOR",
            description="Share of the viewport's pixels recomputed each frame (the paper: 8 %); more is "
                        "sharper while orbiting and slower")
        viewport_budget_ms: FloatProperty(
            name="Frame Time (ms)", default=33.0, min=1.0, max=10000.0,
            description="Target time of a viewport frame; the render cache recomputes as many pixels as fit")
        viewport_pixel_size: IntProperty(
            name="Pixel Size", default=1, min=1, max=16,
            description="Render the viewport at 1/N of its resolution (faster for large regions, blockier)")
        viewport_pause: bpy.props.BoolProperty(
            name="Pause", default=False, description="Stop refining the viewport image (keeps what is shown)")
        viewport_overlay: EnumProperty(
            name="Overlay", default="NONE",
            items=[("NONE", "None", "The rendered image"),
                   ("PRIORITY", "Priority", "The render cache's priority image: bright pixels are recomputed first"),
                   ("AGE", "Point Age", "Frames since each pixel's point was computed (bright: old)"),
                   ("WEIGHT", "ILV Weight", "The ILV interpolation weight W of each point (dark: few or distant records)"),
                   ("RECORDS", "Records", "ILV record positions (orange) over the dimmed image")],
            description="Show the state of the caches instead of the image")
        seed_fraction: FloatProperty(
            name="Seed", default=_ILV.seed_fraction, min=0.0, max=0.2, subtype="FACTOR",
            description="Share of pixels, chosen at random, that get records before the image is computed "
                        "(paper 2.1.2): avoids a scan-line order bias; more costs time up front")
        max_radius_pixels: FloatProperty(
            name="Max Radius (px)", default=_ILV.max_radius_pixels, min=1.0, max=4096.0,
            description="Records cover at most this many pixels: smaller limits blotches, more records")
        pixel_samples: IntProperty(
            name="Pixel Samples", default=_DEFAULTS.pixel_samples, min=1, max=1024,
            description="Camera rays per pixel, distributed by the pixel filter. More smooths edges and "
                        "glass; the hemisphere cells are shared among them, so the gather cost stays the same")
        gather_m: IntProperty(
            name="Zenith Cells (M)", default=_DEFAULTS.gather_m, min=1, max=256,
            description="Zenith splits of the hemisphere gather (paper eq. 5). M x N rays per pixel "
                        "estimate indirect light: more is smoother and slower")
        gather_n: IntProperty(
            name="Azimuth Cells (N)", default=_DEFAULTS.gather_n, min=1, max=512,
            description="Azimuth splits of the hemisphere gather (paper eq. 5). M x N rays per pixel "
                        "estimate indirect light: more is smoother and slower")
        light_samples: IntProperty(
            name="Light Samples", default=_DEFAULTS.light_samples, min=1, max=1024,
            description="Stratified shadow rays per light at each visible point: more gives smoother soft "
                        "shadows from sphere and area lights, at one ray each")
        max_bounces: IntProperty(name="Max Bounces", default=_DEFAULTS.max_bounces, min=0, max=1024,
                                 description="Total bounce limit (as Cycles' Light Paths > Max Bounces)")
        diffuse_bounces: IntProperty(name="Diffuse Bounces", default=_DEFAULTS.diffuse_bounces, min=0, max=1024,
                                     description="Diffuse and glossy bounce limit of the indirect paths "
                                                 "(Cycles' default is 4)")
        glossy_bounces: IntProperty(name="Mirror Bounces", default=_DEFAULTS.glossy_bounces, min=0, max=1024,
                                    description="Limit of perfect mirror reflections along a path")
        transmission_bounces: IntProperty(name="Transmission Bounces", default=_DEFAULTS.transmission_bounces,
                                          min=0, max=1024, description="Limit of refractions along a path")
        seed: IntProperty(name="Seed", default=0, min=0, description="Random seed: the same seed gives the same image")

    return [ILVPreviewSceneSettings]


_classes = []


def register():
    import bpy  # noqa: PLC0415
    from bpy.props import PointerProperty  # noqa: PLC0415

    _classes[:] = _make_classes()
    for cls in _classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.ilv_preview = PointerProperty(type=_classes[0], name="ILV Preview",
                                                  description="ILV Preview render settings")


def unregister():
    import bpy  # noqa: PLC0415

    if hasattr(bpy.types.Scene, "ilv_preview"):
        del bpy.types.Scene.ilv_preview
    for cls in reversed(_classes):
        bpy.utils.unregister_class(cls)
    _classes.clear()
