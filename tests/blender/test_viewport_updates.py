"""Which depsgraph updates make the viewport re-export (a camera-only change keeps every cache)."""
import numpy as np
import pytest

import sample_scenes
from ilv_engine.blender.viewport import _affects_light_transport


@pytest.fixture
def captured(factory):
    bpy = factory
    sample_scenes.build("cornell_box_1", resolution=(16, 16))
    seen = []

    def handler(scene, depsgraph):
        seen.append([_affects_light_transport(u) for u in depsgraph.updates])

    bpy.app.handlers.depsgraph_update_post.append(handler)
    bpy.context.evaluated_depsgraph_get()
    seen.clear()
    yield bpy, seen
    bpy.app.handlers.depsgraph_update_post.remove(handler)


def changes(bpy, seen, edit):
    seen.clear()
    edit()
    bpy.context.view_layer.update()
    return [flag for batch in seen for flag in batch]


def test_moving_the_camera_keeps_the_caches(captured):
    bpy, seen = captured
    flags = changes(bpy, seen, lambda: setattr(bpy.context.scene.camera.location, "x", 0.3))
    assert flags and not any(flags)


def test_moving_a_mesh_or_editing_a_material_or_light_re_exports(captured):
    bpy, seen = captured
    assert any(changes(bpy, seen, lambda: setattr(bpy.data.objects["Short Block"].location, "z", 0.1)))
    white = bpy.data.materials["White"].node_tree.nodes["Principled BSDF"].inputs["Base Color"]
    assert any(changes(bpy, seen, lambda: setattr(white, "default_value", (0.5, 0.5, 0.5, 1.0))))
    light = next(o for o in bpy.data.objects if o.type == "LIGHT")
    assert any(changes(bpy, seen, lambda: setattr(light.data, "energy", 100.0)))


def test_the_redraw_timer_asks_only_when_a_new_image_waits(factory):
    import gc

    from ilv_engine.blender import viewport

    class FakeWorker:
        version = 3

    c = viewport.ViewportController()
    assert not c.needs_redraw()  # no worker yet
    c.worker = FakeWorker()
    assert c.needs_redraw()
    c.drawn_version = 3  # view_draw drew version 3: nothing to ask for
    assert not c.needs_redraw()
    assert viewport._poll_redraws() == viewport.REDRAW_POLL_SECONDS  # headless: no windows, no error
    viewport.ensure_redraw_timer()
    assert factory.app.timers.is_registered(viewport._poll_redraws)
    viewport.stop_redraw_timer()
    assert not factory.app.timers.is_registered(viewport._poll_redraws)
    c.worker = None
    del c
    gc.collect()
    assert len(viewport._CONTROLLERS) == 0
    assert viewport._poll_redraws() is None  # no viewport left: the timer ends itself


def test_re_exports_after_edits_name_exactly_what_changed(factory):
    """The viewport re-exports the whole scene on an edit and keeps the cached light the edit cannot
    reach (``edits.diff_scenes``): two exports of the same scene must compare equal, and an edit
    must show up as that object alone (or as a full change for lights)."""
    from ilv_engine.edits import diff_scenes
    from ilv_engine.blender.export import export_scene

    bpy = factory
    sample_scenes.build("cornell_box_1", resolution=(16, 16))

    def export():
        bpy.context.view_layer.update()
        return export_scene(bpy.context.evaluated_depsgraph_get(), camera=False)

    a = export()
    assert diff_scenes(a, export()).empty
    bpy.context.scene.camera.location.x += 0.3  # a camera move is not an edit of the scene model
    b = export()
    assert diff_scenes(a, b).empty
    bpy.data.objects["Short Block"].location.z += 0.1
    c = export()
    edit = diff_scenes(b, c)
    assert not edit.full and edit.objects == ["Short Block"]
    np.testing.assert_allclose(edit.new_boxes[0][:, 2] - edit.boxes[0][:, 2], 0.1, atol=1e-5)
    red = bpy.data.materials["Red"].node_tree.nodes["Principled BSDF"].inputs["Base Color"]
    red.default_value = (0.9, 0.1, 0.1, 1.0)
    d = export()
    edit = diff_scenes(c, d)
    users = sorted(o.name for o in bpy.data.objects if o.type == "MESH"
                   and any(s.material is not None and s.material.name == "Red" for s in o.material_slots))
    assert not edit.full and edit.objects == users
    light = next(o for o in bpy.data.objects if o.type == "LIGHT")
    light.data.energy *= 2
    assert diff_scenes(d, export()).full


class _PostRecorder:
    """The ViewportWorker methods view_update calls, recorded (no thread, no session)."""

    version = 0

    def __init__(self):
        self.posts, self.paused = [], None

    def post(self, **kwargs):
        self.posts.append(kwargs)

    def set_paused(self, paused):
        self.paused = paused

    def stop(self, timeout=2.0):
        pass


class _Engine:
    def __init__(self):
        self.reports = []

    def report(self, level, message):
        self.reports.append((set(level), message))


def test_view_update_posts_the_scene_settings_whenever_they_change(addon, factory):
    """The viewport re-reads ``session_settings(scene, viewport=True)`` on every update (as Cycles
    does) and hands them to the worker when they differ from the last ones it handed over."""
    from ilv_engine.blender import viewport
    from ilv_engine.blender.properties import session_settings

    bpy = factory
    scene = sample_scenes.build("cornell_box_1", resolution=(16, 16))
    controller = viewport.ViewportController()
    controller.worker = worker = _PostRecorder()
    engine = _Engine()

    def update():
        worker.posts.clear()
        bpy.context.view_layer.update()
        controller.view_update(engine, bpy.context, bpy.context.evaluated_depsgraph_get())
        return [p["settings"] for p in worker.posts if "settings" in p]

    try:
        first = update()
        assert first == [session_settings(scene, viewport=True)] and worker.paused is False
        assert update() == []  # nothing changed: nothing posted (the caches stay)
        light = scene.ilv_preview.light_samples
        scene.ilv_preview.light_samples = light + 3
        (posted,) = update()
        assert posted[0].light_samples == light + 3 and posted[0] != first[0][0]
        assert posted[1:] == first[0][1:]
        assert update() == []
        before = posted
        scene.ilv_preview.irradiance_change = 0.3  # an ILV criterion
        (posted,) = update()
        assert posted[2].criteria.irradiance_change == pytest.approx(0.3) != before[2].criteria.irradiance_change
        assert posted[:2] == before[:2]
        # Blender's render threads (Properties > Performance) are the session's threads
        scene.render.threads_mode = "FIXED"
        scene.render.threads = 3
        (posted,) = update()
        assert posted[0].threads == 3
        scene.render.threads = 1
        (posted,) = update()
        assert posted[0].threads == 1
        # the viewport has no RT: the render cache alone stands in for it
        scene.ilv_preview.method = "RT"
        (posted,) = update()
        assert posted[1] == "rc"
        scene.ilv_preview.viewport_pause = True
        assert update() == [] and worker.paused is True  # pausing is not a settings change
        assert not engine.reports
    finally:
        controller.worker = None
        viewport.stop_redraw_timer()


def test_view_draw_posts_changed_settings_without_a_view_update(addon, factory):
    """Blender 4.3's window sends no view_update when a script sets a render property (the GUI
    harness counted none): view_draw reads the settings too, so the next frame uses them."""
    import types

    from ilv_engine.blender import viewport
    from ilv_engine.blender.properties import session_settings

    bpy = factory
    scene = sample_scenes.build("cornell_box_1", resolution=(16, 16))
    controller = viewport.ViewportController()
    controller.worker = worker = _PostRecorder()
    worker.latest = lambda: (None, 0, {})
    worker.error = None
    eye = np.eye(4)
    context = types.SimpleNamespace(region=types.SimpleNamespace(width=32, height=24),
                                    region_data=types.SimpleNamespace(view_matrix=eye, window_matrix=eye,
                                                                      is_perspective=True))
    depsgraph = types.SimpleNamespace(scene=scene)
    try:
        controller.view_draw(_Engine(), context, depsgraph)
        first = [p["settings"] for p in worker.posts if "settings" in p]
        assert first == [session_settings(scene, viewport=True)]
        worker.posts.clear()
        controller.view_draw(_Engine(), context, depsgraph)
        assert not any("settings" in p for p in worker.posts)  # unchanged: nothing posted
        scene.ilv_preview.light_samples += 3
        controller.view_draw(_Engine(), context, depsgraph)
        (posted,) = [p["settings"] for p in worker.posts if "settings" in p]
        assert posted[0].light_samples == first[0][0].light_samples + 3
    finally:
        controller.worker = None
