"""The viewport worker: latest camera wins, images come with versions, it refines a still view then idles."""
import time

import numpy as np

from core_util import wait
from test_session import ILV, SETTINGS, cam, room
from ilv_engine.camera import orbit_cameras
from ilv_engine.session import ViewportSession
from ilv_engine.worker import ViewportWorker


def test_worker_renders_the_latest_camera_and_goes_idle():
    worker = ViewportWorker(lambda scene: ViewportSession(scene, SETTINGS, "ilv", ILV))
    try:
        c = cam(16, 12)
        worker.post(camera=c, scene=room(), fraction=0.5)
        assert wait(lambda: worker.latest()[1] > 0)
        image, version, stats = worker.latest()
        assert image.shape == (12, 16, 3) and np.isfinite(image).all()
        # many cameras in a row: the worker skips to the newest
        cams = orbit_cameras(c, room(), 6, 10.0)
        for k in cams:
            worker.post(camera=k, fraction=0.5)
        assert wait(lambda: worker.session._camera is cams[-1])
        # a still view converges and the worker goes idle (no busy loop)
        assert wait(lambda: worker.idle, timeout=60)
        v = worker.latest()[1]
        time.sleep(0.3)
        assert worker.latest()[1] == v
        assert worker.error is None
    finally:
        worker.stop()


def test_worker_reports_errors_instead_of_dying():
    def broken(scene):
        raise RuntimeError("boom")

    worker = ViewportWorker(broken)
    try:
        worker.post(camera=cam(8, 8), scene=room())
        assert wait(lambda: worker.error is not None)
        assert "boom" in worker.error and worker._thread.is_alive()
    finally:
        worker.stop()


def test_overlays_show_the_cache_state_and_clear_forgets_it():
    from ilv_engine.render_cache.overlays import KINDS, false_colour
    from ilv_engine.worker import clear_viewport_caches, stats_line

    worker = ViewportWorker(lambda scene: ViewportSession(scene, SETTINGS, "ilv", ILV))
    try:
        c = cam(16, 12)
        worker.post(camera=c, scene=room(), fraction=0.25)
        assert wait(lambda: worker.latest()[1] > 0)
        images = {}
        for kind in KINDS:
            v = worker.latest()[1]
            worker.post(camera=c, fraction=0.25, overlay=kind)
            assert wait(lambda: worker.latest()[1] > v + 1)  # a frame under way may use the old options
            images[kind] = worker.latest()[0]
            assert images[kind].shape == (12, 16, 3) and np.isfinite(images[kind]).all()
        # the false-colour overlays differ from the image and from each other; records are orange dots
        assert not np.allclose(images["PRIORITY"], images["NONE"])
        assert not np.allclose(images["AGE"], images["WEIGHT"])
        orange = np.all(np.isclose(images["RECORDS"], (1.0, 0.35, 0.0)), axis=-1)
        assert orange.any() and not orange.all()
        np.testing.assert_allclose(false_colour(np.array([[0.0, 1.0]]))[0, 1], np.float32([0.993, 0.906, 0.144]) ** 2.2,
                                   rtol=1e-5)
        # clearing: the next frame recomputes every pixel and rebuilds the records
        assert len(worker.session.cache) > 0
        seen = []
        step = worker.session.step

        def recording(*args, **kwargs):
            res = step(*args, **kwargs)
            seen.append(res.stats)
            return res

        worker.session.step = recording  # frames come faster than a poll: record them all
        assert clear_viewport_caches() >= 1  # (a frame already under way may come first)
        assert wait(lambda: any(st["pixels"] == 16 * 12 for st in seen))
        stats = next(st for st in seen if st["pixels"] == 16 * 12)
        assert stats["pixel_share"] == 1.0
        text = stats_line(stats)
        assert "100.0 % px recomputed" in text and "records" in text and "ms" in text
    finally:
        worker.stop()


def test_stopping_the_worker_closes_its_session_threads():
    worker = ViewportWorker(lambda scene: ViewportSession(scene, SETTINGS, "rc"))
    worker.post(camera=cam(8, 8), scene=room(), fraction=0.5)
    assert wait(lambda: worker.latest()[1] > 0)
    session = worker.session
    worker.stop()
    assert not worker._thread.is_alive()
    assert session._pool._shutdown


def test_a_scene_posted_before_the_first_camera_is_kept_and_pause_resumes():
    # view_update hands over the scene before view_draw has a camera (seen in Blender's window)
    worker = ViewportWorker(lambda scene: ViewportSession(scene, SETTINGS, "rc"))
    try:
        worker.post(scene=room())
        time.sleep(0.3)  # the worker wakes and finds no camera yet
        assert worker.session is None
        worker.post(camera=cam(8, 8), fraction=0.5)
        assert wait(lambda: worker.latest()[1] > 0)
        worker.set_paused(True)
        time.sleep(0.3)
        v = worker.latest()[1]
        worker.post(camera=cam(10, 8), fraction=0.5)  # paused: nothing is rendered
        time.sleep(0.3)
        assert worker.latest()[1] == v
        worker.set_paused(False)  # resuming alone (no new camera) starts the work again
        assert wait(lambda: worker.latest()[1] > v)
        assert worker.latest()[0].shape == (8, 10, 3)
    finally:
        worker.stop()


def test_an_object_edit_posted_to_the_worker_keeps_the_light_it_cannot_reach():
    from test_edits import HALL_CAM, hall

    worker = ViewportWorker(lambda scene: ViewportSession(scene, SETTINGS, "ilv", ILV, fraction=0.25))
    try:
        worker.post(camera=HALL_CAM, scene=hall(), fraction=0.25)
        assert wait(lambda: worker.latest()[1] >= 4)
        edited = hall(block_x=-1.2)
        worker.post(scene=edited)
        assert wait(lambda: worker.session.scene is edited)
        s = worker.session
        assert wait(lambda: s.cache.forgotten > 0)  # some records went, not the whole cache
        assert len(s.cache) > s.cache.forgotten
        v = worker.latest()[1]
        assert wait(lambda: worker.latest()[1] > v) and worker.error is None
    finally:
        worker.stop()


def test_after_an_edit_a_converged_view_refines_again():
    # the worker had gone idle on a still view; an edit must not leave the picture at one frame's samples
    from test_edits import room as edit_room

    worker = ViewportWorker(lambda scene: ViewportSession(scene, SETTINGS, "rc"))
    try:
        worker.post(camera=cam(12, 10), scene=edit_room(), fraction=0.5)
        assert wait(lambda: worker.idle, timeout=60)
        v = worker.latest()[1]
        worker.post(scene=edit_room(block_at=(0.3, 0.3)))
        assert wait(lambda: worker.latest()[1] > v)
        assert wait(lambda: worker.idle, timeout=60)
        assert worker.latest()[1] - v >= ViewportWorker._refine_frames({"fraction": 0.5})
        assert worker.error is None
    finally:
        worker.stop()


def test_new_settings_posted_to_the_worker_make_its_next_frames_and_equal_ones_keep_the_caches(monkeypatch):
    """``post(settings=...)`` (the viewport re-reads them on every update): equal settings keep
    every cached point and record; changed light samples, pixel samples or an ILV criterion
    start the caches again, and the frames after are shaded with the new settings and refined
    again until the view converges."""
    import ilv_engine.session as session_module
    from ilv_engine.ilv import Criteria, ILVSettings

    seen = []  # the light samples of every shading call (the worker's thread)
    real = session_module.shade_pixels

    def spy(ctx, st, *args, **kwargs):
        seen.append(st.light_samples)
        return real(ctx, st, *args, **kwargs)

    monkeypatch.setattr(session_module, "shade_pixels", spy)
    worker = ViewportWorker(lambda scene: ViewportSession(scene, SETTINGS, "ilv", ILV))
    try:
        c = cam(12, 10)
        worker.post(camera=c, scene=room(), settings=(SETTINGS, "ilv", ILV), fraction=0.5)
        assert wait(lambda: worker.idle, timeout=60)
        s = worker.session
        resets = []
        reset = s._reset_caches
        s._reset_caches = lambda: (resets.append(worker.latest()[1]), reset())[1]
        cache, points = s.cache, s.points
        records, alive = len(cache), int(points.alive.sum())
        assert records > 0 and alive > 0
        # equal settings (a new but equal tuple, as view_update builds on every update): nothing restarts
        v = worker.latest()[1]
        worker.post(settings=(SETTINGS.with_(), "ilv", ILVSettings(gather_m=8, gather_n=16)))
        assert wait(lambda: worker.latest()[1] > v) and wait(lambda: worker.idle, timeout=60)
        assert not resets and s.cache is cache and len(cache) >= records and s.points is points
        assert worker.session is s and worker.error is None
        for st, ilv in [(SETTINGS.with_(light_samples=3), ILV),
                        (SETTINGS.with_(light_samples=3, pixel_samples=2), ILV),
                        (SETTINGS.with_(light_samples=3, pixel_samples=2),
                         ILVSettings(gather_m=8, gather_n=16, criteria=Criteria(s_curv=0.99)))]:
            v, n = worker.latest()[1], len(resets)
            seen.clear()
            worker.post(settings=(st, "ilv", ilv))
            assert wait(lambda: worker.idle and worker.latest()[1] > v, timeout=60), (st, worker.error, worker.idle, worker.latest()[1] - v)
            assert len(resets) == n + 1 and worker.session is s and worker.error is None
            assert s.settings == st and s.ilv_settings == ilv and s.cache is not cache
            assert s.cache.settings == ilv and len(s.cache) > 0
            # every frame after the change is shaded with the new settings: the first picture and
            # the still view's refinement (a whole F12 pixel's light samples a sample)
            assert set(seen) <= {st.light_samples, st.light_samples * st.pixel_samples}
            assert st.light_samples * st.pixel_samples in seen
            # refined again from the first picture on (not one frame's samples)
            assert worker.latest()[1] - v >= ViewportWorker._refine_frames({"fraction": 0.5})
            cache = s.cache
    finally:
        worker.stop()
