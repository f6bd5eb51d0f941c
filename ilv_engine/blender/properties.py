"""Blender properties: one PropertyGroup registered as ``Scene.ilv_preview`` (as Cycles has ``Scene.cycles``).

The core never reads these: :func:`session_settings` (F12 and every viewport update) turns them into
a :class:`settings.RenderSettings` and an :class:`ilv.ILVSettings`; it is the only place where
properties become settings (the command line calls :func:`settings_from_properties` and
:func:`ilv_settings_from_properties`, which it is made of).

Names: what the Render properties draw is the property's name, short enough for Blender's default
properties width, and no two alike; the tooltip names the paper's symbol and section.

Quality (:data:`QUALITY_PRESETS`): an EnumProperty in the panel, as Blender's denoiser Quality is,
derived from the values (``get``/``set``, nothing stored): choosing Draft, Preview or Final writes the
values below; reading it gives the preset whose values the properties hold, or Custom once one was
edited. (Blender's preset menus, as Cycles' Sampling Presets, are .py files in the user's scripts
folder that an extension would have to install, and they never show which preset is in use.)

========  =======  =============  ============  ============  =========================================
preset    Samples  Light Samples  Pixel cells   Record cells  why
========  =======  =============  ============  ============  =========================================
Final     4        4              8 x 16        32 x 64       today's defaults: every README figure
Preview   4        4              8 x 16        16 x 32       the bench's cheapest ILV rung
Draft     2        2              4 x 8         8 x 16        the bench's ``tiny`` profile (ILV, RT)
========  =======  =============  ============  ============  =========================================

The pixel cells are the M x N gather of equation (5) that a pixel makes itself (the Ray Tracing method,
the render cache without light vectors); the record cells are that of a light vector record (section 4).
The criteria (I, S_curv, S_dir, minimum records) and the radii are the same in every preset: they
decide where records are made, not how noisy each one is. The times and errors of each preset are in
the README (Render properties).
"""
import os

import numpy as np

from ..ilv import Criteria, ILVSettings
from ..settings import RenderSettings

_DEFAULTS = RenderSettings()
_ILV = ILVSettings()
_CRIT = Criteria()

# Property -> value of each quality preset (see the module docstring for why).
QUALITY_PRESETS = {
    "DRAFT": {"pixel_samples": 2, "light_samples": 2, "gather_m": 4, "gather_n": 8,
              "record_gather_m": 8, "record_gather_n": 16},
    "PREVIEW": {"pixel_samples": 4, "light_samples": 4, "gather_m": 8, "gather_n": 16,
                "record_gather_m": 16, "record_gather_n": 32},
    "FINAL": {"pixel_samples": 4, "light_samples": 4, "gather_m": 8, "gather_n": 16,
              "record_gather_m": 32, "record_gather_n": 64},
}
QUALITY_ITEMS = [
    ("DRAFT", "Draft", "Fast and blotchy: 2 samples, 2 light samples, 4 x 8 pixel cells, 8 x 16 record cells"),
    ("PREVIEW", "Preview", "Records of 16 x 32 cells: about half the time of Final, a little blotchier"),
    ("FINAL", "Final", "The defaults (4 samples, 4 light samples, 8 x 16 pixel cells, 32 x 64 record cells), "
                       "which the README's figures were measured with"),
    ("CUSTOM", "Custom", "The sampling settings differ from every preset (choosing this changes nothing)"),
]


def quality_of(props):
    """The identifier of the preset whose values ``props`` hold, or ``"CUSTOM"``."""
    for key, values in QUALITY_PRESETS.items():
        if all(getattr(props, name) == value for name, value in values.items()):
            return key
    return "CUSTOM"


def apply_quality(props, key):
    """Write the values of preset ``key`` into ``props`` (``"CUSTOM"`` writes nothing)."""
    for name, value in QUALITY_PRESETS.get(key, {}).items():
        setattr(props, name, value)


def _quality_get(props):
    key = quality_of(props)
    return next(i for i, item in enumerate(QUALITY_ITEMS) if item[0] == key)


def _quality_set(props, index):
    apply_quality(props, QUALITY_ITEMS[index][0])


def render_threads(render=None):
    """Blender's render threads (Properties > Render > Performance: auto-detected or fixed;
    ``blender -t N`` sets it too); the machine's cores without a scene."""
    count = getattr(render, "threads", None)
    return max(1, int(count)) if count else max(1, os.cpu_count() or 1)


# Viewport pixel size, as Blender's ``RenderSettings.preview_pixel_size`` that Cycles draws (Performance >
# Viewport > Pixel Size): Automatic follows Blender's interface pixel size (``Preferences.system.pixel_size``:
# the display's density times Interface > Resolution Scale) as Cycles' viewport does. The enum's numbers are the sizes themselves,
# so a file saved when this was an IntProperty of 1, 2, 4 or 8 reads back the same size.
PIXEL_SIZE_ITEMS = [
    ("AUTO", "Automatic", "Automatic pixel size, depends on display scaling (Blender's interface pixel size)", 0),
    ("1", "1x", "Render at full resolution", 1),
    ("2", "2x", "Render at 50% resolution", 2),
    ("4", "4x", "Render at 25% resolution", 4),
    ("8", "8x", "Render at 12.5% resolution", 8),
]


def viewport_pixel_size(props, preferences=None) -> int:
    """The viewport's pixel size N (the region / N is rendered): the property's size, or with Automatic
    Blender's rule for its viewports' Automatic pixel size (``BKE_render_preview_pixel_size`` in
    blenkernel/intern/scene.cc, which Cycles' viewport uses): 2 where the interface pixel size
    ``preferences.system.pixel_size`` exceeds 1.5 (a high-density display), else 1 (1 without
    preferences). An old file's size that is no item (3, 16: Blender reads the enum as "") is used as
    it was. Read on the main thread (view_draw), where ``bpy.context.preferences`` may be read."""
    value = getattr(props, "viewport_pixel_size", "AUTO")
    if value in ("1", "2", "4", "8"):
        return int(value)
    if value != "AUTO":  # an old file's IntProperty that is no item (Blender reads it as ""): its own size
        stored = props.get("viewport_pixel_size") if hasattr(props, "get") else None
        if isinstance(stored, int) and stored >= 1:
            return min(stored, 16)  # the old property's max
    system = getattr(preferences, "system", None)
    try:
        return 2 if float(getattr(system, "pixel_size", 1.0)) > 1.5 else 1  # (NaN: 1)
    except (TypeError, ValueError):  # not a number: full resolution
        return 1


def settings_from_properties(props, render=None, viewport=False) -> RenderSettings:
    """The core's settings from ``Scene.ilv_preview`` (and the threads of ``Scene.render``).

    ``viewport``: the 3D view's settings, whose OpenImageDenoise switch is Sampling > Viewport >
    Denoise (``use_preview_denoising``); F12's is Sampling > Render > Denoise (``use_denoising``), as
    in Cycles."""
    return RenderSettings(
        pixel_samples=int(props.pixel_samples),
        gather_m=int(props.gather_m),
        gather_n=int(props.gather_n),
        light_samples=int(props.light_samples),
        max_bounces=int(props.max_bounces),
        diffuse_bounces=int(props.diffuse_bounces),
        glossy_bounces=int(props.glossy_bounces),
        transmission_bounces=int(props.transmission_bounces),
        caustic_photons=int(getattr(props, "caustic_photons", _DEFAULTS.caustic_photons)),
        seed=int(props.seed),
        priority_edges=typed(props.priority_edges),
        priority_change=typed(props.priority_change),
        threads=render_threads(render),
        denoise=bool(props.use_preview_denoising if viewport else props.use_denoising),
    )


def method_of(props, viewport=False):
    """The method of a scene's settings: F12 ``ilv`` or ``rt``; the viewport ``ilv`` or ``rc`` (its
    Ray Tracing is the render cache alone)."""
    method = props.method.lower()
    return "rc" if viewport and method == "rt" else method


def session_settings(scene, viewport=False):
    """(render settings, method, ILV settings) of ``scene``, read anew on every render and viewport
    update so that a change takes effect on the next F12 and the next viewport frame.

    Methods: F12 ``ilv`` or ``rt``; the viewport ``ilv`` or ``rc`` (the render cache alone)."""
    props = scene.ilv_preview
    return (settings_from_properties(props, scene.render, viewport), method_of(props, viewport),
            ilv_settings_from_properties(props))


def typed(value) -> float:
    """The decimal a FloatProperty holds. Blender stores it as float32, so 0.9 reads back as
    0.8999999762; the shortest decimal that rounds to the same float32 is what was typed (and the
    core's default), so F12 and the command line use the same criteria."""
    return float(str(np.float32(value)))


def ilv_settings_from_properties(props) -> ILVSettings:
    """The ILV cache's settings (section 4) from ``Scene.ilv_preview``."""
    return ILVSettings(
        gather_m=int(props.record_gather_m), gather_n=int(props.record_gather_n),
        criteria=Criteria(irradiance_change=typed(props.irradiance_change), s_curv=typed(props.s_curv),
                          s_dir=typed(props.s_dir), min_records=int(props.min_records)),
        min_radius_pixels=typed(props.min_radius_pixels), max_radius_pixels=typed(props.max_radius_pixels),
        seed_fraction=typed(props.seed_fraction),
        neighbour_clamping=bool(props.neighbour_clamping), clamp_extrapolation=bool(props.clamp_extrapolation),
        leak_guard=bool(props.leak_guard), refresh_age=int(props.refresh_age),
        refresh_per_frame=int(props.refresh_per_frame),
    )


def _make_classes():
    import bpy  # noqa: PLC0415
    from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty  # noqa: PLC0415

    class ILVPreviewSceneSettings(bpy.types.PropertyGroup):
        # -- what a user meets first (Sampling) -----------------------------------------------------
        method: EnumProperty(
            name="Method", default="ILV",
            items=[("ILV", "Light Vectors", "Indirect light interpolated from the cache of 5D indirect light "
                    "vectors (the paper's ILV, section 4): far fewer gather rays, some blotches where "
                    "records are sparse", 0),
                   ("RT", "Ray Tracing", "Every pixel gathers its own indirect light (the paper's RT, "
                    "equation 5): slow, the reference", 1)],
            description="How indirect light is computed (the viewport's Ray Tracing is the render cache alone)")
        quality: EnumProperty(
            name="Quality", items=[(key, label, tip, i) for i, (key, label, tip) in enumerate(QUALITY_ITEMS)],
            get=_quality_get, set=_quality_set,
            description="Sets samples and gather sizes at once; Custom once one of them was edited")
        pixel_samples: IntProperty(
            name="Samples", default=_DEFAULTS.pixel_samples, min=1, max=1024,
            description="Camera rays per pixel, spread by the pixel filter: smoother edges and glass; the "
                        "pixel's gather cells are shared among them, so the gather cost stays the same")
        light_samples: IntProperty(
            name="Light Samples", default=_DEFAULTS.light_samples, min=1, max=1024,
            description="Stratified shadow rays per light at each visible point (next-event estimation, "
                        "Ldir of equation 4): smoother soft shadows from sphere and area lights")
        # -- Viewport -------------------------------------------------------------------------------
        viewport_budget: EnumProperty(
            name="Budget", default="FRACTION",
            items=[("FRACTION", "Share of Pixels", "Recompute a fixed share of the pixels each frame", 0),
                   ("TIME", "Time per Frame", "Recompute as many pixels as fit in a frame-time target", 1)],
            description="How many pixels the render cache recomputes per viewport frame (section 5)")
        viewport_fraction: FloatProperty(
            name="Pixel Share", default=0.08, min=0.001, max=1.0, subtype="FACTOR", precision=3,
            description="Share of the viewport's pixels recomputed each frame (the paper: 8 %); more is "
                        "sharper while orbiting and slower")
        viewport_budget_ms: FloatProperty(
            name="Frame Time", default=33.0, min=1.0, max=10000.0,
            description="Target time of a viewport frame in milliseconds; the render cache recomputes as "
                        "many pixels as fit")
        viewport_pixel_size: EnumProperty(
            name="Pixel Size", default="AUTO", items=PIXEL_SIZE_ITEMS,
            description="Pixel size for viewport rendering: the viewport renders 1/N of its region's "
                        "resolution (faster for large regions, blockier), as Cycles' Viewport Pixel Size")
        # -- Denoise (OpenImageDenoise, as Cycles' switches: denoise.py) ----------------------------
        use_denoising: BoolProperty(
            name="Denoise", default=False,
            description="Denoise the rendered image (F12) with OpenImageDenoise, guided by the first hit's "
                        "albedo and normal; the undenoised image is kept as the pass 'Noisy Image'")
        use_preview_denoising: BoolProperty(  # (not "Denoise" again: no two drawn labels alike)
            name="Denoise View", default=False,
            description="Denoise the viewport with OpenImageDenoise once the view has stayed still for a "
                        "few frames, then at most once a second while it refines")
        priority_edges: FloatProperty(
            name="Edge Priority", default=_DEFAULTS.priority_edges, min=0.0, max=1.0, subtype="FACTOR",
            description="Pixels on a depth, normal or object edge are recomputed at least at this priority "
                        "(render cache, section 4.1): sharper silhouettes while orbiting; 0 is off")
        priority_change: FloatProperty(
            name="Noise Priority", default=_DEFAULTS.priority_change, min=0.0, max=10.0,
            description="Pixels whose last sample changed much (temporal variance) are recomputed sooner: "
                        "less flicker where light changes; 0 is off")
        viewport_pause: BoolProperty(
            name="Pause", default=False, description="Stop refining the viewport image (keeps what is shown)")
        viewport_overlay: EnumProperty(
            name="Overlay", default="NONE",
            items=[("NONE", "None", "The rendered image"),
                   ("PRIORITY", "Priority", "The render cache's priority image: bright pixels are recomputed first"),
                   ("AGE", "Point Age", "Frames since each pixel's point was computed (bright: old)"),
                   ("WEIGHT", "ILV Weight", "The ILV interpolation weight W of each point (section 4.4; "
                    "dark: few or distant records)"),
                   ("RECORDS", "Records", "ILV record positions (orange) over the dimmed image")],
            description="Show the state of the caches instead of the image")
        # -- Light Vectors (the cache of section 4) -------------------------------------------------
        record_gather_m: IntProperty(
            name="Zenith Cells", default=_ILV.gather_m, min=2, max=256,
            description="Zenith cells M of the gather that makes a light vector record (equation 5): more "
                        "makes records less noisy (fewer blotches) and each record dearer")
        record_gather_n: IntProperty(
            name="Azimuth Cells", default=_ILV.gather_n, min=2, max=512,
            description="Azimuth cells N of the gather that makes a light vector record (equation 5)")
        irradiance_change: FloatProperty(
            name="Accuracy", default=_CRIT.irradiance_change, min=0.01, max=10.0,
            description="The paper's I (section 4.2): largest relative change of irradiance, predicted by a "
                        "record's gradient, over which it is interpolated; lower is more accurate and "
                        "makes more records (as Radiance's ambient accuracy)")
        s_curv: FloatProperty(
            name="Curvature", default=_CRIT.s_curv, min=0.0, max=0.9999, precision=3,
            description="The paper's S_curv (section 4.2): smallest cosine between the normals of a record "
                        "and of a point that uses it; higher follows curved surfaces better, more records")
        s_dir: FloatProperty(
            name="Direction", default=_CRIT.s_dir, min=0.0, max=0.9999, precision=3,
            description="The paper's S_dir (section 4.2), glossy surfaces: smallest cosine between the view "
                        "directions of a record and of its use; higher keeps highlights sharper, more records")
        min_records: IntProperty(
            name="Min Records", default=_CRIT.min_records, min=1, max=16,
            description="A point with fewer valid records than this gets a record of its own (figure 2): "
                        "more smooths the interpolation at the cost of more records")
        min_radius_pixels: FloatProperty(
            name="Min Radius", default=_ILV.min_radius_pixels, min=0.0, max=64.0, subtype="PIXEL",
            description="Records cover at least this many pixels (bounds r_B, section 4.2): larger is faster "
                        "in corners, blurrier")
        max_radius_pixels: FloatProperty(
            name="Max Radius", default=_ILV.max_radius_pixels, min=1.0, max=4096.0, subtype="PIXEL",
            description="Records cover at most this many pixels (bounds r_B): smaller limits blotches, "
                        "more records")
        # -- Stability (issue 16: the README's "Where it fails" measures each on and off) -----------
        neighbour_clamping: BoolProperty(
            name="Clamp Radii", default=_ILV.neighbour_clamping,
            description="A record's radius is at most a neighbour's radius plus their distance (Krivanek et "
                        "al. 2006): a small feature one record found shrinks its neighbours too, fewer "
                        "blotches in corners and crevices")
        clamp_extrapolation: BoolProperty(
            name="Clamp Range", default=_ILV.clamp_extrapolation,
            description="Irradiance extrapolated by a record's gradient stays within what the records at that "
                        "point measured: no bright or dark overshoot along corners")
        leak_guard: BoolProperty(
            name="Leak Guard", default=_ILV.leak_guard,
            description="A shadow ray between each point and every record it would use: records behind a "
                        "wall count nothing, so light does not leak through thin walls (costs rays)")
        refresh_age: IntProperty(
            name="Refresh Age", default=_ILV.refresh_age, min=0, max=10000,
            description="Viewport, while the view stays: records this many frames old are gathered again and "
                        "averaged in (less noisy records, fading blotches); 0 is off")
        refresh_per_frame: IntProperty(
            name="Refresh Max", default=_ILV.refresh_per_frame, min=1, max=1024,
            description="At most this many records gathered again per viewport frame")
        seed_fraction: FloatProperty(
            name="Seed Pixels", default=_ILV.seed_fraction, min=0.0, max=0.2, subtype="FACTOR", precision=3,
            description="Share of pixels, chosen at random, that get records before the image is computed "
                        "(section 2.1.2): avoids a scan-line order bias; more costs time up front")
        # -- Advanced -------------------------------------------------------------------------------
        gather_m: IntProperty(
            name="Pixel Zenith", default=_DEFAULTS.gather_m, min=1, max=256,
            description="Zenith cells M of the gather a pixel makes itself (equation 5; the Ray Tracing "
                        "method, the render cache without light vectors): M x N rays, more is smoother")
        gather_n: IntProperty(
            name="Pixel Azimuth", default=_DEFAULTS.gather_n, min=1, max=512,
            description="Azimuth cells N of the gather a pixel makes itself (equation 5): M x N rays per "
                        "pixel, shared among its samples")
        seed: IntProperty(name="Seed", default=_DEFAULTS.seed, min=0,
                          description="Random seed: the same seed gives the same image")
        diagnostics: BoolProperty(
            name="Diagnostics", default=False,
            description="Add the passes 'ILV Weight' (the interpolation weight W of each pixel, section 4.4; "
                        "0 where no record is valid) and 'ILV Records' (where the light vector records are)")
        # -- Light Paths (Cycles' names and defaults) -----------------------------------------------
        max_bounces: IntProperty(name="Max Bounces", default=_DEFAULTS.max_bounces, min=0, max=1024,
                                 description="Total bounce limit (as Cycles' Light Paths > Max Bounces)")
        diffuse_bounces: IntProperty(name="Diffuse Bounces", default=_DEFAULTS.diffuse_bounces, min=0, max=1024,
                                     description="Diffuse and glossy bounce limit of the indirect paths "
                                                 "(Cycles' default is 4)")
        glossy_bounces: IntProperty(name="Mirror Bounces", default=_DEFAULTS.glossy_bounces, min=0, max=1024,
                                    description="Limit of perfect mirror reflections along a path")
        transmission_bounces: IntProperty(name="Transmission Bounces", default=_DEFAULTS.transmission_bounces,
                                          min=0, max=1024, description="Limit of refractions along a path")
        caustic_photons: IntProperty(
            name="Caustic Photons", default=_DEFAULTS.caustic_photons, min=0, max=1 << 24,
            description="Photons shot from the lights at the mirrors and glass, whose density gives the caustics "
                        "(light through mirrors or glass onto other surfaces) everywhere; 0: the gathers' rays "
                        "find the caustics (noisier). Nothing is shot in a scene without mirrors or glass")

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
