"""The Render properties panels' draw() with a recording layout (headless Blender has no UI to draw into).

Every property a panel shows must exist on the settings it is drawn from, every button's operator
must be registered, and the panels show only when ILV Preview is the engine.
"""
import types

import pytest


class _Layout:
    """Stands in for bpy.types.UILayout: records what is drawn and checks it against RNA."""

    def __init__(self, bpy, record):
        self._bpy, self._record = bpy, record
        self.use_property_split = self.use_property_decorate = False
        self.active = self.enabled = True

    def prop(self, data, name, **kwargs):
        rna = data.bl_rna.properties
        assert name in rna, f"{type(data).__name__} has no property {name!r}"
        self._record.append(("prop", name))

    def operator(self, idname, **kwargs):
        group, op = idname.split(".")
        assert op in dir(getattr(self._bpy.ops, group)), f"operator {idname} is not registered"
        self._record.append(("operator", idname))

    def _sub(self, *args, **kwargs):
        return _Layout(self._bpy, self._record)

    column = row = box = split = _sub

    def label(self, **kwargs):
        self._record.append(("label", kwargs.get("text")))

    def separator(self, **kwargs):
        pass


def _draw(bpy, panel, scene):
    record = []
    fake = types.SimpleNamespace(layout=_Layout(bpy, record))
    fake.begin = types.MethodType(panel.begin, fake)
    context = types.SimpleNamespace(scene=scene, engine=scene.render.engine)
    panel.draw(fake, context)
    return record


@pytest.mark.parametrize("method", ["RT", "ILV"])
@pytest.mark.parametrize("budget", ["FRACTION", "TIME"])
def test_every_panel_draws_existing_properties_and_operators(addon, factory, method, budget):
    bpy = factory
    from ilv_engine.blender import ui

    scene = bpy.context.scene
    scene.render.engine = "ILV_PREVIEW"
    props = scene.ilv_preview
    props.method = method
    props.viewport_budget = budget
    drawn = {}
    for panel in ui.classes:
        assert panel.poll(types.SimpleNamespace(engine="ILV_PREVIEW"))
        assert not panel.poll(types.SimpleNamespace(engine="CYCLES"))
        drawn[panel.bl_label] = _draw(bpy, panel, scene)
    viewport = drawn["Viewport"]
    assert ("prop", "viewport_fraction" if budget == "FRACTION" else "viewport_budget_ms") in viewport
    for name in ("viewport_pixel_size", "viewport_pause", "viewport_overlay"):
        assert ("prop", name) in viewport
    assert ("operator", "ilv_preview.clear_caches") in viewport
    assert ("operator", "ilv_preview.compare_cycles") in viewport
    assert ("prop", "gather_m") in drawn["Sampling"] and ("prop", "s_dir") in drawn["Indirect Light Vectors"]


def test_a_misspelt_property_is_caught_by_the_recording_layout(addon, factory):
    bpy = factory
    layout = _Layout(bpy, [])
    with pytest.raises(AssertionError):
        layout.prop(bpy.context.scene.ilv_preview, "no_such_setting")
    with pytest.raises(AssertionError):
        layout.operator("ilv_preview.no_such_operator")


def test_blenders_own_panels_include_the_engine(addon, factory):
    bpy = factory
    for name in ("RENDER_PT_format", "RENDER_PT_output", "RENDER_PT_color_management", "RENDER_PT_frame_range"):
        panel = getattr(bpy.types, name)
        assert "ILV_PREVIEW" in panel.COMPAT_ENGINES, name
