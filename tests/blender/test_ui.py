"""The Render properties panels' draw() with a recording layout (headless Blender has no UI to draw into).

Every property a panel shows must exist on the settings it is drawn from, every button's operator
must be registered, and the panels show only when ILV Preview is the engine. What a user reads:
distinct labels that fit Blender's default properties width, quality presets that set what they
document, and property defaults that are the core's defaults (the README's figures were measured
with them).
"""
import dataclasses
import re
import sys
import types

import pytest

# Blender 4.3's window (1280 x 800, default layout) clipped "Normal Threshold (S curv)" to "Normal Thre…",
# "Minimum Records" to "Minimum Re…" and "Zenith Cells (M)" to "Zenith Cells …": 75-76 px in Blender's
# UI font at 11 pt with the ellipsis, so a label up to 75 px is shown whole there.
LABEL_FONT_SIZE = 11
LABEL_MAX_PX = 75.0


class _Layout:
    """Stands in for bpy.types.UILayout: records what is drawn and checks it against RNA."""

    def __init__(self, bpy, record, labels):
        self._bpy, self._record, self._labels = bpy, record, labels
        self.use_property_split = self.use_property_decorate = False
        self.active = self.enabled = True

    def prop(self, data, name, text=None, **kwargs):
        rna = data.bl_rna.properties
        assert name in rna, f"{type(data).__name__} has no property {name!r}"
        self._record.append(("prop", name))
        self._labels.append((rna[name].name if text is None else text, name))

    def operator(self, idname, **kwargs):
        group, op = idname.split(".")
        assert op in dir(getattr(self._bpy.ops, group)), f"operator {idname} is not registered"
        self._record.append(("operator", idname))

    def _sub(self, *args, **kwargs):
        return _Layout(self._bpy, self._record, self._labels)

    column = row = box = split = _sub

    def label(self, **kwargs):
        self._record.append(("label", kwargs.get("text")))

    def separator(self, **kwargs):
        pass


def _draw(bpy, panel, scene, labels=None):
    record = []
    fake = types.SimpleNamespace(layout=_Layout(bpy, record, [] if labels is None else labels))
    fake.begin = types.MethodType(panel.begin, fake)
    context = types.SimpleNamespace(scene=scene, engine=scene.render.engine)
    panel.draw(fake, context)
    return record


def _module(addon, name):
    """A module of the registered extension (its classes are the ones Blender knows)."""
    return sys.modules[f"{addon.__name__}.ilv_engine.{name}"]


def _draw_all(bpy, addon, scene):
    """{panel label: record} of every panel, and [(label, property)] of everything drawn."""
    ui = _module(addon, "blender.ui")
    drawn, labels = {}, []
    for panel in ui.classes:
        drawn[panel.bl_label] = _draw(bpy, panel, scene, labels)
    return drawn, labels


@pytest.mark.parametrize("method", ["RT", "ILV"])
@pytest.mark.parametrize("budget", ["FRACTION", "TIME"])
def test_every_panel_draws_existing_properties_and_operators(addon, factory, method, budget):
    bpy = factory
    ui = _module(addon, "blender.ui")
    scene = bpy.context.scene
    scene.render.engine = "ILV_PREVIEW"
    props = scene.ilv_preview
    props.method = method
    props.viewport_budget = budget
    drawn = {}
    for panel in ui.classes:
        assert panel.poll(types.SimpleNamespace(engine="ILV_PREVIEW"))
        assert not panel.poll(types.SimpleNamespace(engine="CYCLES"))
        assert getattr(bpy.types, panel.__name__) is panel, f"{panel.__name__} is not registered"
        drawn[panel.bl_label] = _draw(bpy, panel, scene)
    viewport = drawn["Viewport"]
    assert ("prop", "viewport_fraction" if budget == "FRACTION" else "viewport_budget_ms") in viewport
    for name in ("viewport_pixel_size", "viewport_pause", "viewport_overlay"):
        assert ("prop", name) in viewport
    assert ("operator", "ilv_preview.clear_caches") in viewport
    assert ("operator", "ilv_preview.compare_cycles") in viewport
    assert ("prop", "gather_m") in drawn["Advanced"] and ("prop", "s_dir") in drawn["Light Vectors"]


def test_the_panels_are_laid_out_as_cycles_does(addon, factory):
    """Sampling first with what a user understands; the method's internals in closed sub-panels."""
    bpy = factory
    ui = _module(addon, "blender.ui")
    scene = bpy.context.scene
    scene.render.engine = "ILV_PREVIEW"
    by_name = {panel.__name__: panel for panel in ui.classes}
    order = [panel.__name__ for panel in ui.classes]
    for panel in ui.classes:
        parent = getattr(panel, "bl_parent_id", None)
        if parent:  # a sub-panel registers after its parent
            assert parent in by_name and order.index(parent) < order.index(panel.__name__), panel.__name__
    drawn, _ = _draw_all(bpy, addon, scene)
    assert drawn["Sampling"][:3] == [("prop", "method"), ("prop", "quality"), ("prop", "pixel_samples")]
    assert ui.ILVPREVIEW_PT_viewport.bl_parent_id == "ILVPREVIEW_PT_sampling"
    assert "DEFAULT_CLOSED" not in getattr(ui.ILVPREVIEW_PT_viewport, "bl_options", set())
    for panel in (ui.ILVPREVIEW_PT_light_vectors, ui.ILVPREVIEW_PT_advanced, ui.ILVPREVIEW_PT_light_paths,
                  ui.ILVPREVIEW_PT_performance):
        assert "DEFAULT_CLOSED" in panel.bl_options, panel.__name__
    criteria = {"record_gather_m", "record_gather_n", "irradiance_change", "s_curv", "s_dir", "min_records",
                "min_radius_pixels", "max_radius_pixels", "seed_fraction"}
    assert criteria <= {name for kind, name in drawn["Light Vectors"] if kind == "prop"}
    assert not criteria & {name for kind, name in drawn["Sampling"] + drawn["Viewport"] if kind == "prop"}
    light_paths = {name for kind, name in drawn["Light Paths"] if kind == "prop"}
    assert light_paths == {"max_bounces", "diffuse_bounces", "glossy_bounces", "transmission_bounces",
                           "caustic_photons"}


@pytest.mark.parametrize("mode", ["AUTO", "FIXED"])
def test_the_threads_panel_draws_blenders_render_threads_which_the_core_uses(addon, factory, mode):
    bpy = factory
    ui = _module(addon, "blender.ui")
    properties = _module(addon, "blender.properties")
    scene = bpy.context.scene
    scene.render.engine = "ILV_PREVIEW"
    scene.render.threads_mode = mode
    if mode == "FIXED":
        scene.render.threads = 3
    record = _draw(bpy, ui.ILVPREVIEW_PT_performance_threads, scene)
    assert record == [("prop", "threads_mode"), ("prop", "threads")]
    assert ui.ILVPREVIEW_PT_performance_threads.bl_parent_id == "ILVPREVIEW_PT_performance"
    st, _, _ = properties.session_settings(scene)
    assert st.threads == scene.render.threads
    if mode == "FIXED":
        assert st.threads == 3
    assert not hasattr(scene.ilv_preview, "threads")  # one thread setting: Blender's


def test_no_two_properties_share_a_label_and_every_label_fits(addon, factory):
    import blf

    bpy = factory
    scene = bpy.context.scene
    scene.render.engine = "ILV_PREVIEW"
    props = scene.ilv_preview
    names = [p.name for p in props.bl_rna.properties if p.identifier != "rna_type"]
    assert len(names) == len(set(names)), sorted(n for n in names if names.count(n) > 1)
    drawn = {}
    for method in ("ILV", "RT"):
        for budget in ("FRACTION", "TIME"):
            props.method, props.viewport_budget = method, budget
            for label, name in _draw_all(bpy, addon, scene)[1]:
                drawn.setdefault(label, set()).add(name)
    shared = {label: names for label, names in drawn.items() if len(names) > 1}
    assert not shared, shared
    assert "viewport_budget_ms" in drawn["Frame Time"] and "seed" in drawn["Seed"]
    assert drawn["Seed Pixels"] == {"seed_fraction"}
    blf.size(0, LABEL_FONT_SIZE)
    widths = {label: blf.dimensions(0, label)[0] for label in drawn}
    assert blf.dimensions(0, "Normal Threshold (S curv)")[0] > LABEL_MAX_PX  # the measure sees the old clipping
    too_wide = {label: w for label, w in widths.items() if w > LABEL_MAX_PX}
    assert not too_wide, too_wide


def _documented_presets(doc):
    """{preset key: {property: value}} read from the table in properties.py's docstring."""
    rows = re.findall(r"^(Final|Preview|Draft)\s+(\d+)\s+(\d+)\s+(\d+) x (\d+)\s+(\d+) x (\d+)\s", doc, re.M)
    keys = ("pixel_samples", "light_samples", "gather_m", "gather_n", "record_gather_m", "record_gather_n")
    return {row[0].upper(): dict(zip(keys, map(int, row[1:]))) for row in rows}


def test_each_quality_preset_sets_what_it_documents_and_an_edit_shows_custom(addon, factory):
    bpy = factory
    properties = _module(addon, "blender.properties")
    props = bpy.context.scene.ilv_preview
    documented = _documented_presets(properties.__doc__)
    assert documented == properties.QUALITY_PRESETS
    assert props.quality == "FINAL"  # a new scene holds the defaults
    for key, values in properties.QUALITY_PRESETS.items():
        props.quality = key
        assert {name: getattr(props, name) for name in values} == values
        assert props.quality == key
        before = {name: getattr(props, name) for name in ("s_curv", "max_bounces", "viewport_fraction")}
        props.pixel_samples = values["pixel_samples"] + 1  # a manual edit afterwards
        assert props.quality == "CUSTOM"
        props.quality = "CUSTOM"  # choosing Custom changes nothing
        assert props.pixel_samples == values["pixel_samples"] + 1
        props.pixel_samples = values["pixel_samples"]
        assert props.quality == key
        assert {name: getattr(props, name) for name in before} == before  # presets leave the rest alone
    final = properties.QUALITY_PRESETS["FINAL"]
    for key in ("DRAFT", "PREVIEW"):  # cheaper than Final in every ray count, cheaper in one at least
        preset = properties.QUALITY_PRESETS[key]
        costs = [(preset[a] * preset[b], final[a] * final[b]) for a, b in
                 (("pixel_samples", "light_samples"), ("gather_m", "gather_n"),
                  ("record_gather_m", "record_gather_n"))]
        assert all(c <= f for c, f in costs) and any(c < f for c, f in costs), key


def test_a_preset_takes_effect_through_session_settings(addon, factory):
    bpy = factory
    properties = _module(addon, "blender.properties")
    scene = bpy.context.scene
    scene.ilv_preview.quality = "DRAFT"
    st, method, ilv = properties.session_settings(scene, viewport=True)
    draft = properties.QUALITY_PRESETS["DRAFT"]
    assert (st.pixel_samples, st.light_samples, st.gather_m, st.gather_n) == (
        draft["pixel_samples"], draft["light_samples"], draft["gather_m"], draft["gather_n"])
    assert (ilv.gather_m, ilv.gather_n) == (draft["record_gather_m"], draft["record_gather_n"])
    assert method == "ilv"


def test_the_default_properties_are_the_cores_defaults(addon, factory):
    bpy = factory
    properties = _module(addon, "blender.properties")
    settings = _module(addon, "settings")
    ilv = _module(addon, "ilv")
    scene = bpy.data.scenes.new("fresh")
    props = scene.ilv_preview
    expected = settings.RenderSettings(threads=properties.render_threads(scene.render))
    assert properties.settings_from_properties(props, scene.render).as_dict() == expected.as_dict()
    assert dataclasses.asdict(properties.ilv_settings_from_properties(props)) == dataclasses.asdict(ilv.ILVSettings())
    final = properties.QUALITY_PRESETS["FINAL"]  # Final is the defaults, literally
    assert {k: final[k] for k in ("pixel_samples", "light_samples", "gather_m", "gather_n")} == {
        k: getattr(settings.RenderSettings(), k) for k in ("pixel_samples", "light_samples", "gather_m", "gather_n")}
    assert (final["record_gather_m"], final["record_gather_n"]) == (ilv.ILVSettings().gather_m,
                                                                    ilv.ILVSettings().gather_n)
    assert props.method == "ILV" and props.quality == "FINAL"
    props.s_curv, props.seed_fraction = 0.93, 0.0125  # float32 in Blender: what was typed reaches the core
    read = properties.ilv_settings_from_properties(props)
    assert (read.criteria.s_curv, read.seed_fraction) == (0.93, 0.0125)


def test_a_misspelt_property_is_caught_by_the_recording_layout(addon, factory):
    bpy = factory
    layout = _Layout(bpy, [], [])
    with pytest.raises(AssertionError):
        layout.prop(bpy.context.scene.ilv_preview, "no_such_setting")
    with pytest.raises(AssertionError):
        layout.operator("ilv_preview.no_such_operator")


def test_blenders_own_panels_include_the_engine(addon, factory):
    bpy = factory
    for name in ("RENDER_PT_format", "RENDER_PT_output", "RENDER_PT_color_management", "RENDER_PT_frame_range"):
        panel = getattr(bpy.types, name)
        assert "ILV_PREVIEW" in panel.COMPAT_ENGINES, name


# -- pixel size and denoising (issue 14) ----------------------------------------------------
def test_the_viewport_pixel_size_is_cycles_enum_and_keeps_old_files_sizes(addon, factory):
    """Items and numbers as Cycles' preview_pixel_size, Automatic the default; the enum's numbers are
    the sizes, so a file saved with the old IntProperty (1, 2, 4, 8) reads back the same size, and
    one that held another size (3) keeps it."""
    bpy = factory
    properties = _module(addon, "blender.properties")
    props = bpy.context.scene.ilv_preview
    rna = props.bl_rna.properties["viewport_pixel_size"]
    assert rna.type == "ENUM" and props.viewport_pixel_size == "AUTO"
    assert [(i.identifier, i.value) for i in rna.enum_items] == [("AUTO", 0), ("1", 1), ("2", 2), ("4", 4), ("8", 8)]
    prefs = lambda size: types.SimpleNamespace(system=types.SimpleNamespace(pixel_size=size))  # noqa: E731
    # Blender's own rule (BKE_render_preview_pixel_size): 2 above an interface pixel size of 1.5, else 1
    assert properties.viewport_pixel_size(props, bpy.context.preferences) == (
        2 if bpy.context.preferences.system.pixel_size > 1.5 else 1)
    assert [properties.viewport_pixel_size(props, prefs(s)) for s in (1.0, 2.0, 1.4, 1.6, 3.0, 0.5, float("nan"))] == [
        1, 2, 1, 2, 2, 1, 1]
    assert properties.viewport_pixel_size(props, None) == 1
    for old in (1, 2, 4, 8, 3):  # what an IntProperty stored
        props["viewport_pixel_size"] = old
        assert properties.viewport_pixel_size(props, prefs(2.0)) == old
    assert props.viewport_pixel_size == ""  # Blender reads 3 as no item (with a warning)
    props.viewport_pixel_size = "4"
    assert properties.viewport_pixel_size(props, prefs(2.0)) == 4


def test_each_denoise_switch_feeds_its_own_render(addon, factory):
    """Sampling > Render > Denoise is F12's, Sampling > Viewport > Denoise View the viewport's (Cycles'
    use_denoising and use_preview_denoising), both off by default."""
    bpy = factory
    properties = _module(addon, "blender.properties")
    scene = bpy.context.scene
    props = scene.ilv_preview
    assert (props.use_denoising, props.use_preview_denoising) == (False, False)
    for f12, view in ((True, False), (False, True), (True, True), (False, False)):
        props.use_denoising, props.use_preview_denoising = f12, view
        assert properties.session_settings(scene)[0].denoise is f12
        assert properties.session_settings(scene, viewport=True)[0].denoise is view
        assert properties.settings_from_properties(props, scene.render).denoise is f12


class _ActiveLayout(_Layout):
    """A recording layout that also records whether each property is drawn greyed (``active``)."""

    def __init__(self, bpy, record, labels, active=True):
        super().__init__(bpy, record, labels)
        self.active = active

    def prop(self, data, name, text=None, **kwargs):
        super().prop(data, name, text, **kwargs)
        self._record.append(("active", name, self.active))

    def _sub(self, *args, **kwargs):
        return _ActiveLayout(self._bpy, self._record, self._labels, self.active)

    column = row = box = split = _sub


def _draw_active(bpy, panel, scene):
    record = []
    fake = types.SimpleNamespace(layout=_ActiveLayout(bpy, record, []))
    fake.begin = types.MethodType(panel.begin, fake)
    panel.draw(fake, types.SimpleNamespace(scene=scene, engine=scene.render.engine))
    return record


@pytest.mark.parametrize("available", [True, False])
def test_the_denoise_checkboxes_are_where_cycles_has_them_and_say_when_the_library_is_missing(
        addon, factory, monkeypatch, available):
    bpy = factory
    ui = _module(addon, "blender.ui")
    scene = bpy.context.scene
    scene.render.engine = "ILV_PREVIEW"
    reason = "OpenImageDenoise not found beside Blender (set ILV_PREVIEW_OIDN)"
    denoiser = types.SimpleNamespace(available=available, message=None if available else reason)
    fake = types.ModuleType(f"{addon.__name__}.ilv_engine.denoise")
    fake.get_denoiser = lambda: denoiser
    monkeypatch.setitem(sys.modules, fake.__name__, fake)
    assert ui.ILVPREVIEW_PT_sampling_render.bl_parent_id == "ILVPREVIEW_PT_sampling"
    assert ui.ILVPREVIEW_PT_sampling_render.bl_label == "Render"
    for panel, switch, other in ((ui.ILVPREVIEW_PT_sampling_render, "use_denoising", "use_preview_denoising"),
                                 (ui.ILVPREVIEW_PT_viewport, "use_preview_denoising", "use_denoising")):
        record = _draw_active(bpy, panel, scene)
        assert ("prop", switch) in record and ("prop", other) not in record, panel.__name__
        assert ("active", switch, available) in record  # greyed where the library is missing
        labels = [r[1] for r in record if r[0] == "label"]
        assert labels == ([] if available else ["Not available: " + reason])


def test_the_denoiser_status_never_raises_into_a_panel(addon, factory, monkeypatch):
    ui = _module(addon, "blender.ui")
    fake = types.ModuleType(f"{addon.__name__}.ilv_engine.denoise")

    def broken():
        raise OSError("libOpenImageDenoise.so.2: cannot open shared object file")

    fake.get_denoiser = broken
    monkeypatch.setitem(sys.modules, fake.__name__, fake)
    available, reason = ui.denoiser_status()
    assert available is False and "cannot open shared object file" in reason
    monkeypatch.delitem(sys.modules, fake.__name__)
    available, reason = ui.denoiser_status()  # the real module (or its absence): a status either way
    assert isinstance(available, bool) and (reason is None) == available
