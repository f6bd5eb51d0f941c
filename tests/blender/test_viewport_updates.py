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


# -- the viewport's pixel size and bad input (issue 14) --------------------------------------
class _DrawEngine(_Engine):
    """The RenderEngine methods view_draw calls, recorded."""

    def __init__(self):
        super().__init__()
        self.stats = []

    def update_stats(self, stats, info):
        self.stats.append(info)

    def bind_display_space_shader(self, scene):
        pass

    def unbind_display_space_shader(self):
        pass


class _Texture:
    """Stands in for draw.ImageTexture (headless Blender has no GPU context): keeps what it is given."""

    def __init__(self):
        self.image, self.version = None, -1

    def update(self, image, version):
        self.image, self.version = np.array(image), version

    def draw(self, *args):
        pass

    def free(self):
        pass


def _region_context(width, height, view, window, perspective=True, pixel_size=1.0):
    import types

    return types.SimpleNamespace(
        region=types.SimpleNamespace(width=width, height=height),
        region_data=types.SimpleNamespace(view_matrix=np.asarray(view), window_matrix=np.asarray(window),
                                          is_perspective=perspective),
        preferences=types.SimpleNamespace(system=types.SimpleNamespace(pixel_size=pixel_size)))


def _camera_view(bpy, scene, width, height):
    """The scene camera's view and projection for a region of ``width`` x ``height`` (as rv3d's)."""
    cam = scene.camera
    depsgraph = bpy.context.evaluated_depsgraph_get()
    window = cam.calc_matrix_camera(depsgraph, x=width, y=height)
    return np.array(cam.matrix_world.inverted()), np.array(window)


def test_view_draw_renders_the_pixel_size_of_the_property_or_of_blenders_preferences(addon, factory):
    """Pixel Size as Cycles' viewport one: Automatic follows Blender's interface pixel size (2 above
    1.5, else 1), 1x-8x divide the region; the camera handed to the worker has the region / N pixels."""
    from ilv_engine.blender import viewport

    bpy = factory
    scene = sample_scenes.build("cornell_box_1", resolution=(16, 16))
    controller = viewport.ViewportController()
    controller.worker = worker = _PostRecorder()
    worker.latest = lambda: (None, 0, {})
    worker.error = None
    view, window = _camera_view(bpy, scene, 640, 400)
    depsgraph = types_depsgraph(scene)

    def posted(pixel_size_property, preferences_pixel_size):
        scene.ilv_preview.viewport_pixel_size = pixel_size_property
        worker.posts.clear()
        context = _region_context(640, 400, view, window, pixel_size=preferences_pixel_size)
        controller.view_draw(_DrawEngine(), context, depsgraph)
        camera = controller._posted[0]  # the camera last handed over (an unchanged one is not posted again)
        assert all(p["camera"] is camera for p in worker.posts if "camera" in p)
        return camera.width, camera.height

    try:
        assert scene.ilv_preview.viewport_pixel_size == "AUTO"  # the default, as Cycles'
        assert posted("AUTO", 1.0) == (640, 400)
        assert posted("AUTO", 2.0) == (320, 200)  # a high-density display
        assert posted("AUTO", 1.4) == (640, 400)
        assert posted("AUTO", 0.5) == (640, 400)  # at least 1
        assert posted("2", 1.0) == (320, 200)
        assert posted("8", 2.0) == (80, 50)  # a fixed size ignores the preferences
    finally:
        controller.worker = None


def types_depsgraph(scene):
    import types

    return types.SimpleNamespace(scene=scene)


@pytest.fixture
def live_viewport(addon, factory, monkeypatch):
    """A controller with its real worker and session on Cornell Box 1 (no GPU: the texture is
    recorded). ``frame(context)`` draws until a new image is shown and returns (image, worker error,
    the last stats line); the render cache recomputes a frame-time budget of pixels."""
    import time

    from ilv_engine.blender import draw, viewport

    bpy = factory
    monkeypatch.setattr(draw, "ImageTexture", _Texture)
    scene = sample_scenes.build("cornell_box_1", resolution=(16, 16))
    props = scene.ilv_preview
    props.viewport_budget, props.viewport_budget_ms = "TIME", 30.0
    props.viewport_pixel_size = "1"
    controller = viewport.ViewportController()
    engine = _DrawEngine()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    controller.view_update(engine, bpy.context, depsgraph)

    def frame(context, timeout=120.0):
        """The first image of the view in ``context`` (a still view's refinements of the last view
        can arrive before the worker takes the new camera: they are drawn and passed over)."""
        drawn = controller.texture.version if controller.texture is not None else -1
        size = (context.region.height, context.region.width)  # pixel size 1
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < timeout:
            controller.view_draw(engine, context, depsgraph)
            tex = controller.texture
            if tex is not None and tex.version > drawn and tex.image.shape[:2] == size \
                    and controller.worker._last_camera is controller._posted[0]:
                return tex.image, controller.worker.error, engine.stats[-1]
            time.sleep(0.02)
        raise AssertionError(f"no new image in {timeout} s (worker error: {controller.worker.error})")

    yield bpy, scene, controller, engine, frame
    controller.free()
    viewport.stop_redraw_timer()


def _sensible(image, height, width):
    assert image.shape[:2] == (height, width)
    assert np.isfinite(image).all() and (image >= 0).all()


def test_a_1x1_region_gives_a_one_pixel_image_and_the_next_frame_recovers(live_viewport):
    bpy, scene, controller, engine, frame = live_viewport
    view, window = _camera_view(bpy, scene, 1, 1)
    image, error, _ = frame(_region_context(1, 1, view, window))
    _sensible(image, 1, 1)
    assert error is None and not engine.reports
    assert image.max() > 0  # the one pixel sees the lit box
    view, window = _camera_view(bpy, scene, 24, 16)  # the region grows again
    image, error, _ = frame(_region_context(24, 16, view, window))
    _sensible(image, 16, 24)
    assert error is None and image.mean() > 0


def test_an_orthographic_view_renders(live_viewport):
    bpy, scene, controller, engine, frame = live_viewport
    cam = scene.camera.data
    cam.type, cam.ortho_scale = "ORTHO", 1.2 * max(scene.camera.dimensions) + 1.0
    view, window = _camera_view(bpy, scene, 24, 16)
    assert window[3][3] == pytest.approx(1.0)  # an orthographic projection
    ortho, error, _ = frame(_region_context(24, 16, view, window, perspective=False))
    _sensible(ortho, 16, 24)
    assert error is None and not engine.reports
    assert ortho.mean() > 0.01 and (ortho.max(axis=2) > 0).mean() > 0.5  # the box fills most of the view


def test_a_view_from_inside_an_object_renders_and_the_next_frame_recovers(live_viewport):
    """The eye inside Cornell Box 1's short block sees the block's inner faces (as Cycles does:
    nothing to report), no error; back outside, the box again."""
    from mathutils import Matrix

    bpy, scene, controller, engine, frame = live_viewport
    block = bpy.data.objects["Short Block"]
    centre = sum((block.matrix_world @ v.co for v in block.data.vertices), block.location * 0) / len(block.data.vertices)
    eye = scene.camera.matrix_world.copy()
    eye.translation = centre
    inside = np.array(eye.inverted())
    _, window = _camera_view(bpy, scene, 24, 16)
    image, error, _ = frame(_region_context(24, 16, inside, window))
    _sensible(image, 16, 24)
    assert error is None and not engine.reports
    view, window = _camera_view(bpy, scene, 24, 16)
    outside, error, _ = frame(_region_context(24, 16, view, window))
    _sensible(outside, 16, 24)
    assert error is None and (outside.max(axis=2) > 0).mean() > 0.5


def test_a_view_that_cannot_be_rendered_says_why_and_the_next_frame_recovers(live_viewport):
    bpy, scene, controller, engine, frame = live_viewport
    view, window = _camera_view(bpy, scene, 24, 16)
    broken = np.array(view)
    broken[:3, :3] = 0.0  # a zero scale: a singular view
    image, error, stats = frame(_region_context(24, 16, broken, window))
    _sensible(image, 16, 24)
    assert error and "singular" in error and "singular" in stats  # the status bar says why
    image, error, stats = frame(_region_context(24, 16, view, window))
    _sensible(image, 16, 24)
    assert error is None and "error" not in stats and image.mean() > 0


def _array_bytes(obj, seen=None, depth=0):
    """Bytes of the numpy arrays reachable from ``obj``'s attributes (a session and its caches)."""
    seen = set() if seen is None else seen
    if id(obj) in seen or depth > 4:
        return 0
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        return obj.nbytes if obj.base is None else 0
    if isinstance(obj, dict):
        items = obj.values()
    elif isinstance(obj, (list, tuple)):
        items = obj
    elif hasattr(obj, "__dict__") and type(obj).__module__.startswith(("ilv_engine", "numpy")):
        items = vars(obj).values()
    else:
        return 0
    return sum(_array_bytes(v, seen, depth + 1) for v in items)


def test_a_4k_region_costs_what_its_caches_need(live_viewport):
    """3840 x 2160 at pixel size 1: a first image, and the session's arrays are the point cache (2
    points a pixel, 63 bytes each: ~1 GB at 4K) and a few per-pixel images, nothing more. Measured
    (2 cores, HEAD of issue 14's start): 1195 MiB of arrays, 151 bytes a pixel, peak RSS 1.9 GB, the
    first frame 51 s (it shades 8 % of the pixels whatever the budget: no cost a pixel is known yet)."""
    bpy, scene, controller, engine, frame = live_viewport
    w, h = 3840, 2160
    view, window = _camera_view(bpy, scene, w, h)
    image, error, stats = frame(_region_context(w, h, view, window), timeout=300.0)
    _sensible(image, h, w)
    assert error is None and not engine.reports
    session = controller.worker.session
    points = session.points
    total = _array_bytes(session)
    per_pixel = total / (w * h)
    print(f"4K session arrays: {total / 2**20:.0f} MiB, {per_pixel:.0f} bytes a pixel; stats: {stats}")
    assert per_pixel < 250, per_pixel  # 2 x 63-80 bytes of points (part C adds 17) + per-pixel images
    assert points.capacity <= 2 * w * h
