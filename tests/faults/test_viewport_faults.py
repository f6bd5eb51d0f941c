"""Finding 6: the viewport's degenerate views and the error that stuck in its status line."""
import os
import sys
import types

import numpy as np
import pytest

import faultlib

sys.path.insert(0, os.path.join(faultlib.ROOT, "tests", "core"))
from core_util import box, wait  # noqa: E402
from ilv_engine.ilv import ILVSettings  # noqa: E402
from ilv_engine.scene import POINT, Camera, SceneModel  # noqa: E402
from ilv_engine.session import ViewportSession  # noqa: E402
from ilv_engine.settings import RenderSettings  # noqa: E402
from ilv_engine.worker import ViewportWorker  # noqa: E402
from blender_util import StandInTexture, StandInViewportEngine  # noqa: E402

SETTINGS = RenderSettings(light_samples=1, gather_m=4, gather_n=8, threads=1)
ILV = ILVSettings(gather_m=4, gather_n=8)


def room():
    sc = SceneModel()
    sc.add_mesh(box((-1, -1, 0), (1, 1, 2)), sc.materials.add("wall", base_color=(0.7,) * 3, specular=0.0),
                name="Room")
    sc.lights.add(POINT, position=(0.3, -0.2, 1.7), power=(60.0,) * 3, radius=0.05)
    return sc


def good(w=16, h=12):
    return Camera.look_at((0.0, -0.95, 1.0), (0.0, 1.0, 0.7), fov_deg=70, width=w, height=h)


def _with(camera, view=None, projection=None):
    return Camera(camera.view_matrix if view is None else view,
                  camera.projection_matrix if projection is None else projection, camera.width, camera.height)


def _nan_view():
    c = good()
    v = c.view_matrix.copy()
    v[0, 0] = np.nan
    return _with(c, view=v)


def _inf_translation():
    c = good()
    v = c.view_matrix.copy()
    v[1, 3] = np.inf
    return _with(c, view=v)


def _zero_scale():
    c = good()
    v = c.view_matrix.copy()
    v[:3, :3] = 0.0  # an object (or view) scaled to 0
    return _with(c, view=v)


def _singular_projection():
    c = good()
    p = c.projection_matrix.copy()
    p[3] = 0.0  # no w: every point projects to infinity
    return _with(c, projection=p)


def _beyond_float32():
    c = good()
    return _with(c, view=c.view_matrix * 1e200)


def _no_pixels():
    c = good()
    return Camera(c.view_matrix, c.projection_matrix, 0, 12)


DEGENERATE = [(_nan_view, "the view's transform is not finite"),
              (_inf_translation, "the view's transform is not finite"),
              (_zero_scale, "the view's transform is singular (a zero scale?)"),
              (_singular_projection, "the view's projection is singular"),
              (_beyond_float32, "the view's transform is not finite"),
              (_no_pixels, "the view has no pixels (0 x 12)")]


@pytest.mark.parametrize("method", ["rt", "rc", "ilv"])
def test_a_degenerate_view_gives_a_black_frame_and_a_message_and_the_next_good_view_recovers(method):
    """Finding 6: NaN, inf, a zero scale, a singular projection, a matrix beyond float32 or no
    pixels raise nothing out of ``session.step()`` (it raised LinAlgError): a black frame of the
    view's size (at least 1 x 1) with the reason in its stats' "message"; the caches are untouched,
    the next good view renders as if the bad one had not come, and a 1 x 1 view renders."""
    s = ViewportSession(room(), SETTINGS, method, ILV, progressive=True, records_per_frame=16, seed=2)
    twin = ViewportSession(room(), SETTINGS, method, ILV, progressive=True, records_per_frame=16, seed=2)
    try:
        first = s.step(good())
        twin.step(good())
        assert "message" not in first.stats and first.image.mean() > 0
        with np.errstate(all="raise"):  # (no NaN arithmetic on the way either)
            for make, message in DEGENERATE:
                bad = make()
                res = s.step(bad)
                assert res.stats["message"] == message
                assert res.image.shape == (max(bad.height, 1), max(bad.width, 1), 3)
                assert not res.image.any() and res.stats["pixels"] == 0
        again, twin_again = s.step(good()), twin.step(good())
        assert "message" not in again.stats and np.isfinite(again.image).all()
        np.testing.assert_array_equal(again.image, twin_again.image)  # as if no bad view had come
        tiny = s.step(good(1, 1))  # the smallest good view is no degenerate one
        assert tiny.image.shape == (1, 1, 3) and np.isfinite(tiny.image).all() and "message" not in tiny.stats
    finally:
        s.close()
        twin.close()


def test_the_workers_error_is_cleared_by_the_next_good_frame():
    """Finding 6: ``worker.error`` says what the last frame could not do (a degenerate view's
    message with a black frame and an idle worker; an exception's one line) and is None again
    after the next good frame (it stuck, so the status line showed the old error forever)."""
    def make(scene):
        session = ViewportSession(scene, SETTINGS, "ilv", ILV, progressive=True, records_per_frame=16)
        step = session.step

        def failing_at_height_10(camera, **options):
            if camera.height == 10:
                raise RuntimeError("boom")
            return step(camera, **options)

        session.step = failing_at_height_10
        return session

    worker = ViewportWorker(make)
    try:
        worker.post(camera=good(), scene=room(), fraction=0.5)
        assert wait(lambda: worker.latest()[1] > 0) and worker.error is None
        v = worker.latest()[1]
        worker.post(camera=_nan_view())
        assert wait(lambda: worker.latest()[1] > v and worker.idle), worker.error
        image, _, stats = worker.latest()
        assert worker.error == stats["message"] == "the view's transform is not finite"
        assert not image.any()
        worker.post(camera=good())
        assert wait(lambda: worker.error is None), worker.error
        image = worker.latest()[0]
        assert np.isfinite(image).all() and image.mean() > 0
        worker.post(camera=good(16, 10))  # an exception in a frame: one line, then a good frame clears it
        assert wait(lambda: worker.error is not None) and worker.error == "RuntimeError: boom"
        worker.post(camera=good(16, 11))
        assert wait(lambda: worker.error is None and worker.latest()[0].shape == (11, 16, 3)), worker.error
    finally:
        worker.stop()


def test_the_status_line_shows_a_degenerate_views_message_and_then_the_frame_stats_again(addon, factory):
    """Finding 6 through Blender's glue: view_draw with a NaN view matrix raises nothing, the status
    line says "the view's transform is not finite", and after a good view it shows the frame's
    stats again, not the old error."""
    import sample_scenes
    from ilv_engine.blender import viewport

    bpy = factory
    scene = sample_scenes.build("cornell_box_1", resolution=(16, 16))
    scene.ilv_preview.gather_m, scene.ilv_preview.gather_n = 4, 8
    scene.ilv_preview.record_gather_m, scene.ilv_preview.record_gather_n = 4, 8
    depsgraph = bpy.context.evaluated_depsgraph_get()
    controller = viewport.ViewportController()
    controller.texture = StandInTexture()
    engine = StandInViewportEngine()
    cam = scene.camera
    view = np.array(cam.matrix_world.inverted())
    window = np.array(cam.calc_matrix_camera(depsgraph, x=32, y=24))

    def draw(view_matrix):
        rv3d = types.SimpleNamespace(view_matrix=view_matrix, window_matrix=window, is_perspective=True)
        context = types.SimpleNamespace(region=types.SimpleNamespace(width=32, height=24), region_data=rv3d)
        controller.view_draw(engine, context, depsgraph)
        return engine.status[-1] if engine.status else ""

    try:
        controller.view_update(engine, bpy.context, depsgraph)
        worker = controller.worker
        draw(view)
        assert wait(lambda: worker.latest()[1] > 0 and worker.error is None), worker.error
        assert draw(view).startswith("ILV Preview | ")
        bad = view.copy()
        bad[0, 0] = np.nan
        draw(bad)
        assert wait(lambda: worker.error is not None)
        assert draw(bad) == "ILV Preview | error: the view's transform is not finite"
        draw(view)
        assert wait(lambda: worker.error is None), worker.error
        text = draw(view)
        assert text.startswith("ILV Preview | ") and text.endswith(("Refining", "Converged")) and "error" not in text
        assert not any("Error" in m for _, m in engine.reports)
    finally:
        controller.free()
        viewport.stop_redraw_timer()
