"""The viewport session (render cache + ILV cache behind step(camera)), driven without Blender."""
import numpy as np
import pytest

from core_util import box
from ilv_engine.ilv import ILVSettings
from ilv_engine.methods import render
from ilv_engine.scene import POINT, Camera, SceneModel
from ilv_engine.camera import orbit_cameras
from ilv_engine.session import ViewportSession
from ilv_engine.settings import RenderSettings


def room():
    sc = SceneModel()
    w = sc.materials.add("wall", base_color=(0.7, 0.7, 0.7), specular=0.0)
    r = sc.materials.add("red", base_color=(0.8, 0.2, 0.2), specular=0.0)
    sc.add_mesh(box((-1, -1, 0), (1, 1, 2)), w, name="Room")
    sc.add_mesh(box((-0.4, -0.2, 0), (0.1, 0.3, 0.7)), r, name="Block")
    sc.lights.add(POINT, position=(0.3, -0.2, 1.7), power=(60.0,) * 3, radius=0.05)
    return sc


def cam(w=24, h=20):
    return Camera.look_at((0.0, -0.95, 1.0), (0.0, 1.0, 0.7), fov_deg=70, width=w, height=h)


SETTINGS = RenderSettings(light_samples=2, gather_m=8, gather_n=16, threads=1)
ILV = ILVSettings(gather_m=8, gather_n=16)


@pytest.mark.parametrize("method", ["rc", "ilv"])
def test_budget_and_fraction(method):
    s = ViewportSession(room(), SETTINGS, method, ILV, fraction=0.1)
    c = cam()
    first = s.step(c)
    assert first.stats["pixels"] == 24 * 20  # the first picture computes every pixel
    assert np.isfinite(first.image).all() and first.image.mean() > 0
    nxt = s.step(orbit_cameras(c, s.scene, 3, 4.0)[1])
    assert nxt.stats["pixels"] == round(0.1 * 24 * 20)
    assert nxt.stats["ms"] > 0


def test_a_still_camera_converges_to_the_f12_image():
    sc = room()
    c = cam(16, 12)
    s = ViewportSession(sc, SETTINGS, "rc", fraction=0.25, seed=3)
    for _ in range(120):
        img = s.step(c).image
    from ilv_engine.render_cache.reproject import reproject

    shown = reproject(s.points, c, view=s.view_id).point
    assert (shown >= 0).all()
    assert (s.points.samples[shown] > 1).mean() > 0.9  # refined, not just replaced
    from ilv_engine.integrator import RenderContext

    ref, _ = render(RenderContext.build(sc), c, SETTINGS.with_(pixel_samples=16, gather_m=16, gather_n=32), "rt")
    assert img.mean() == pytest.approx(ref.combined.mean(), rel=0.05)
    err = np.abs(img - ref.combined).mean() / ref.combined.mean()
    # measured 0.036 and relMSE 0.0037 (the 16-sample reference's noise and the session's); a
    # display filter 2.5 times too wide gives relMSE 0.018
    assert err < 0.07
    from ilv_engine.metrics import relmse

    assert relmse(img, ref.combined) < 0.0075


def test_determinism_under_a_fixed_seed():
    a = ViewportSession(room(), SETTINGS, "ilv", ILV, seed=5)
    b = ViewportSession(room(), SETTINGS, "ilv", ILV, seed=5)
    cams = orbit_cameras(cam(), a.scene, 3, 6.0)
    for c in cams:
        ia, ib = a.step(c).image, b.step(c).image
    np.testing.assert_array_equal(ia, ib)


def test_resize_keeps_working_and_scene_edit_invalidates():
    s = ViewportSession(room(), SETTINGS, "ilv", ILV)
    s.step(cam(24, 20))
    img = s.step(cam(32, 16)).image
    assert img.shape == (16, 32, 3) and np.isfinite(img).all()
    assert len(s.cache) > 0
    edited = room()
    edited.materials.base_color[1] = (0.2, 0.2, 0.8)
    s.set_scene(edited)
    assert len(s.cache) == 0 and len(s.points) == 0
    assert s.step(cam(32, 16)).stats["pixels"] == 32 * 16


def test_fast_orbit_leaves_no_holes_after_refinement():
    s = ViewportSession(room(), SETTINGS, "rc", fraction=0.15)
    c = cam()
    cams = orbit_cameras(c, s.scene, 2, 25.0)  # a big jump: disocclusions
    s.step(cams[0])
    res = s.step(cams[1])
    for _ in range(12):
        res = s.step(cams[1])
    from ilv_engine.render_cache.reproject import reproject

    frame = reproject(s.points, cams[1], view=s.view_id)
    assert frame.empty.mean() < 0.01
    assert np.isfinite(res.image).all()


def test_orbit_cameras_rotate_about_the_bounding_box_centre():
    sc = room()
    c = cam()
    cams = orbit_cameras(c, sc, 5, 90.0)
    eye0, eye4 = cams[0].position, cams[-1].position
    centre = np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(eye0, c.position, atol=1e-9)
    # counter-clockwise seen from +Z by 90 degrees: (x, y) -> (-y, x) about the centre
    rel = eye0 - centre
    np.testing.assert_allclose(eye4 - centre, [-rel[1], rel[0], rel[2]], atol=1e-9)


def test_a_frame_time_budget_sets_the_sample_count():
    s = ViewportSession(room(), SETTINGS, "rc", fraction=0.05)
    cams = orbit_cameras(cam(32, 24), s.scene, 4, 6.0)
    s.step(cams[0])
    s.step(cams[1])  # measures the cost of a sample
    small = s.step(cams[2], budget_ms=1.0).stats["pixels"]
    large = s.step(cams[3], budget_ms=10_000.0).stats["pixels"]
    assert small < large == 32 * 24
    assert small >= 16


def test_a_still_view_samples_more_than_its_fixed_work_within_a_cap():
    """``sample_count``: a moving frame whose fixed work overruns the budget samples its quarter of the
    budget; the k-th still frame min(k, STILL_SHADE_RATIO) times the fixed work's worth, at most
    STILL_SHADE_MAX_S (a frame is not stopped when the camera moves again)."""
    from ilv_engine.render_cache import samples as S  # noqa: PLC0415

    npx, rate = 10 ** 7, 1e-5  # (10 us a sample)

    def count(overhead_s, still_frames):  # (in 10 us samples: int() of a float quotient)
        return pytest.approx(S.sample_count(npx, 0.1, 50.0, rate, overhead_s, still_frames), abs=1)

    assert count(0.1, 0) == round(S.MIN_SHADE_SHARE * 0.05 / rate)  # moving: a quarter of 50 ms
    assert count(0.01, 0) == round(0.04 / rate)  # moving, the fixed work within the budget: what is left
    assert count(0.1, 1) == round(0.1 / rate)
    assert count(0.1, 2) == round(0.2 / rate)
    assert count(0.1, 99) == round(S.STILL_SHADE_RATIO * 0.1 / rate)
    assert count(1.0, 99) == round(S.STILL_SHADE_MAX_S / rate)  # (a 1280 x 800 view on two cores)
    assert count(0.001, 99) == round(0.049 / rate)  # light fixed work: the budget as before


def test_a_thin_wall_seen_from_its_other_side_shows_that_side():
    # one two-sided quad at x = 0, lit from -x only: its +x side is black
    from core_util import quad

    sc = SceneModel()
    m = sc.materials.add("wall", base_color=(0.8, 0.8, 0.8), specular=0.0)
    sc.add_mesh(quad((0, 0, 1), (0, 1, 0), (0, 0, 1)), m, name="Wall")
    sc.lights.add(POINT, position=(-1.0, 0.0, 1.0), power=(50.0,) * 3, radius=0.01)
    front = Camera.look_at((-3, 0, 1), (0, 0, 1), fov_deg=40, width=24, height=24)
    back = Camera.look_at((3, 0, 1), (0, 0, 1), fov_deg=40, width=24, height=24)
    s = ViewportSession(sc, SETTINGS, "rc", fraction=0.02)
    lit = s.step(front).image
    assert lit.mean() > 0.05
    dark = s.step(back).image  # 2 % of the pixels recomputed: the rest is what reprojection shows
    assert dark.mean() < 0.02 * lit.mean()


def test_points_hidden_behind_a_wall_edge_are_not_shown():
    # a room corner seen from outside the room after an orbit: older points on the back wall just
    # behind the side wall's edge lie at nearly the side wall's depth; depth culling cannot tell,
    # the pixels' primary rays (gbuffer.keep_visible) do
    from ilv_engine.render_cache.reproject import reproject

    sc = SceneModel()
    w = sc.materials.add("wall", base_color=(0.7, 0.7, 0.7), specular=0.0)
    faces = box((-1, -1, 0), (1, 1, 2))
    sc.add_mesh(np.concatenate([faces[:6], faces[8:]]), w, name="Open room")  # no -y wall
    sc.lights.add(POINT, position=(0.3, 0.2, 1.7), power=(60.0,) * 3, radius=0.05)
    s = ViewportSession(sc, SETTINGS, "rc", fraction=0.3)
    inside = Camera.look_at((0.0, -0.9, 1.0), (0.0, 1.0, 0.9), fov_deg=80, width=32, height=32)
    s.step(inside)
    s.points.grow_older()  # points of an earlier frame (those of the last frame are exempt from culling)
    outside = Camera.look_at((1.6, -2.5, 1.6), (0.0, 0.0, 1.0), fov_deg=60, width=32, height=32)
    bare = reproject(s.points, outside, view=s.view_id + 1)  # depth culling alone
    slots = bare.point[bare.point >= 0]
    hidden = s._occluded(outside, s.points.position[slots], s.points.normal[slots])
    assert hidden.sum() >= 3  # it would show points the side wall hides
    s.step(outside)
    shown = set(s.last_frame.point[s.last_frame.point >= 0].tolist())
    # (one may stay: its pixel's centre sees the ceiling it lies on, the point itself just behind the edge)
    assert shown and len(set(slots[hidden].tolist()) & shown) <= 0.1 * hidden.sum()
    assert s._hidden >= hidden.sum()  # those pixels were emptied (and filled from the wall they show)


def test_progressive_start_shows_a_first_picture_at_once_then_converges():
    # the viewport's mode: the first picture is only the frame's share of pixels (holes filled),
    # and each frame makes at most a few records; points without any get a small RT gather and W = 0
    sc = room()
    c = cam(16, 12)
    s = ViewportSession(sc, SETTINGS, "ilv", ILV, fraction=0.25, seed=2, progressive=True, records_per_frame=3)
    first = s.step(c)
    assert first.stats["pixels"] == round(0.25 * 16 * 12)
    assert first.stats["records_created"] <= 3
    assert np.isfinite(first.image).all() and (first.image.max(axis=-1) > 0).all()
    assert "record_budget" not in vars(s.cache)  # the budget is the frame's argument (RecordPolicy), not kept
    for _ in range(150):
        res = s.step(c)
        assert res.stats["records_created"] <= 3
    # all pixels end up shaded from records (W > 0) and close to the complete (non-progressive) picture
    assert (s.last_frame.weight > 0).mean() > 0.95
    ref = ViewportSession(sc, SETTINGS, "ilv", ILV, fraction=0.25, seed=2)
    for _ in range(150):
        full = ref.step(c).image
    assert res.image.mean() == pytest.approx(full.mean(), rel=0.05)


def test_a_first_picture_larger_than_a_chunk_is_shaded_in_chunks(monkeypatch):
    import ilv_engine.session as session_module

    monkeypatch.setattr(session_module, "SHADE_CHUNK", 100)
    calls = []
    original = session_module.shade_pixels

    def counting(ctx, st, camera, px, py, *args, **kwargs):
        calls.append(len(px))
        return original(ctx, st, camera, px, py, *args, **kwargs)

    monkeypatch.setattr(session_module, "shade_pixels", counting)
    s = ViewportSession(room(), SETTINGS, "rc")
    img = s.step(cam(24, 20)).image
    assert sum(calls) == 24 * 20 and max(calls) <= 100 and len(calls) >= 5
    assert np.isfinite(img).all() and img.mean() > 0
    s.close()


def test_refining_a_still_view_never_averages_into_a_point_of_another_view():
    # a point of an earlier view that wins a pixel where this view sees only the (black) background
    # (such points come from silhouette pixels whose filtered sample hit a wall while the centre ray
    # missed); this view's samples there must replace it, not be averaged into it
    from core_util import quad
    from ilv_engine.camera import generate_rays

    sc = SceneModel()
    m = sc.materials.add("wall", base_color=(0.8, 0.8, 0.8), specular=0.0)
    sc.add_mesh(quad((0, 0, 1), (0, 1, 0), (0, 0, 1)), m, name="Wall")
    sc.lights.add(POINT, position=(-1.0, 0.0, 1.0), power=(50.0,) * 3, radius=0.01)
    b = Camera.look_at((-3, 1.6, 1), (0, 1.6, 1), fov_deg=50, width=24, height=24)  # the wall to one side
    s = ViewportSession(sc, SETTINGS, "rc", fraction=0.25)
    s.step(b)
    o, d = generate_rays(b, np.array([3.5]), np.array([12.5]))
    assert not s.ctx.tracer.intersect(o, d).hit[0]
    from ilv_engine.render_cache.reproject import reproject

    own = reproject(s.points, b, view=s.view_id).point[12, 3]
    s.points.alive[own] = False  # the pixel's own point is gone (evicted): the stranger wins it
    s.points.add((o + 5.0 * d).astype(np.float32), np.ones((1, 3), np.float32), view=s.view_id - 1)
    assert reproject(s.points, b, view=s.view_id).color[12, 3].max() == 1.0
    for _ in range(40):
        img = s.step(b).image
    assert img[12, 3].max() == 0.0


def test_a_point_sits_where_its_own_sample_ray_hit():
    # silhouette pixels: with a filter wider than the pixel, a sample could hit the wall while the
    # pixel's centre saw the (black) background; the wall's colour then sat on a far background point
    from core_util import quad

    sc = SceneModel()
    m = sc.materials.add("wall", base_color=(0.8, 0.8, 0.8), specular=0.0)
    sc.add_mesh(quad((0, 0, 1), (0, 1, 0), (0, 0, 1)), m, name="Wall")
    sc.lights.add(POINT, position=(-1.0, 0.0, 1.0), power=(50.0,) * 3, radius=0.01)
    c = Camera.look_at((-3, 0.3, 1.2), (0, 0.3, 1.2), fov_deg=60, width=32, height=32)
    s = ViewportSession(sc, SETTINGS.with_(filter_type="BLACKMAN_HARRIS", filter_width=1.5), "rc", fraction=0.5)
    for _ in range(6):
        s.step(c)
    alive = s.points.alive
    background = alive & (np.linalg.norm(s.points.position, axis=1) > 100.0)
    wall = alive & ~background
    assert background.sum() > 50 and wall.sum() > 50
    pure = background & ~s.points.mixed
    assert s.points.radiance[pure].max() == 0.0  # the world is black
    # mixed points (silhouette pixels refined with samples of both) are not shown to another view
    from ilv_engine.render_cache.reproject import reproject

    moved = orbit_cameras(c, sc, 2, 5.0)[1]
    shown = reproject(s.points, moved, view=s.view_id + 1).point
    assert s.points.mixed.any() and not s.points.mixed[shown[shown >= 0]].any()
    assert (s.points.radiance[wall].max(axis=1) > 0).all()  # lit side, seen from the light's side



def test_a_moving_camera_takes_one_f12_samples_light_samples_and_a_still_one_a_whole_pixels(monkeypatch):
    import ilv_engine.session as session_module

    seen = []
    real = session_module.shade_pixels

    def spy(ctx, st, *args, **kwargs):
        seen.append(st.light_samples)
        return real(ctx, st, *args, **kwargs)

    monkeypatch.setattr(session_module, "shade_pixels", spy)
    st = SETTINGS.with_(pixel_samples=4, light_samples=3)
    s = ViewportSession(room(), st, "rc", fraction=0.2)
    c = cam()
    cams = orbit_cameras(c, s.scene, 3, 6.0)
    s.step(cams[0])  # the first picture: the camera has not been still
    s.step(cams[1])  # moving
    assert set(seen) == {3}
    seen.clear()
    s.step(cams[1])  # still: refining
    assert set(seen) == {12}


def _record_threads(monkeypatch):
    """The names of the threads ILVCache.create runs on, in call order."""
    import threading

    from ilv_engine.ilv.cache import ILVCache

    names = []
    real = ILVCache.create

    def spy(self, *args, **kwargs):
        names.append(threading.current_thread().name)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(ILVCache, "create", spy)
    return names


def test_a_moving_frame_leaves_its_records_to_the_records_thread(monkeypatch):
    names = _record_threads(monkeypatch)
    s = ViewportSession(room(), SETTINGS.with_(threads=2), "ilv", ILV, fraction=0.3, seed=2)
    cams = orbit_cameras(cam(48, 40), s.scene, 3, 30.0)
    s.step(cams[0])  # the first picture: its records at once, on the shading threads
    assert names and not any(n.startswith("ilv-records") for n in names)
    n_first = len(s.cache)
    names.clear()
    moved = s.step(cams[1])
    assert np.isfinite(moved.image).all()
    for job in s._records_jobs:  # let it finish (the next moving frame would end it after its current call)
        job.result()
    s._join_records()
    # every record the moving frame wanted was made after it, on the records thread, and is in
    assert names and all(n.startswith("ilv-records") for n in names)
    assert len(s.cache) > n_first
    # the points that waited for them were shaded with W = 0: the next frame resamples them first
    assert (s.points.weight[s.points.alive & (s.points.age == 0)] == 0).any()
    names.clear()
    s.step(cams[1])  # still: refinement makes its records at once
    assert not s._records_jobs
    assert not any(n.startswith("ilv-records") for n in names)
    s.step(cams[2])
    assert s._records_jobs
    s.close()  # ends and joins the records job of the last moving frame
    assert not s._records_jobs


def test_one_thread_makes_every_record_in_order(monkeypatch):
    names = _record_threads(monkeypatch)
    s = ViewportSession(room(), SETTINGS, "ilv", ILV, fraction=0.3, seed=2)  # threads=1
    for c in orbit_cameras(cam(48, 40), s.scene, 3, 30.0):
        s.step(c)
        assert not s._records_jobs
    assert names and not any(n.startswith("ilv-records") for n in names)
    s.close()


def test_deferred_records_do_not_depend_on_the_order_the_threads_filed_them():
    from ilv_engine.ilv.cache import ILVCache
    from ilv_engine.integrator import RenderContext, subset_of

    sc = room()
    ctx = RenderContext.build(sc)
    c = cam(24, 20)
    # the first hits of the pixels, split in two parts as two shading threads would file them
    from ilv_engine.camera import generate_rays
    from ilv_engine.integrator import surface_at

    o, d = generate_rays(c, np.arange(24 * 20) % 24 + 0.5, np.arange(24 * 20) // 24 + 0.5)
    surf = surface_at(ctx, o, d, ctx.tracer.intersect(o, d))
    parts = [subset_of(surf, np.arange(0, 200)), subset_of(surf, np.arange(200, len(surf.p)))]
    made = []
    for order in (parts, parts[::-1]):
        cache = ILVCache(ctx, SETTINGS, ILV)
        n = cache.create_deferred(list(order), np.random.default_rng(4), camera=c)
        made.append(cache.records.position[:len(cache)].copy())
        assert n == len(cache) > 0
    np.testing.assert_array_equal(made[0], made[1])
    # a budget caps them
    cache = ILVCache(ctx, SETTINGS, ILV)
    assert cache.create_deferred(parts, np.random.default_rng(4), camera=c, budget=3) == 3 == len(cache)
    # a stop ends them after the call (of at most ``batch`` records) it is in
    import threading

    stop = threading.Event()
    cache = ILVCache(ctx, SETTINGS, ILV)
    real = cache.create

    def create_then_stop(*args, **kwargs):
        ids = real(*args, **kwargs)
        stop.set()
        return ids

    cache.create = create_then_stop
    assert cache.create_deferred(parts, np.random.default_rng(4), camera=c, stop=stop, batch=2) == 2 == len(cache)
    assert cache.create_deferred(parts, np.random.default_rng(4), camera=c, stop=stop) == 0


def test_records_the_records_thread_makes_count_in_a_frame():
    s = ViewportSession(room(), SETTINGS.with_(threads=2), "ilv", ILV, fraction=0.3, seed=2)
    cams = orbit_cameras(cam(48, 40), s.scene, 4, 30.0)
    import time

    made = []
    for c in cams:
        made.append(s.step(c).stats["records_created"])
        time.sleep(0.1)  # the caller's work between frames (the thread goes on meanwhile)
    s._join_records()
    # every record is counted in one frame (the last frame's thread work is ended by close, uncounted)
    assert sum(made) == len(s.cache) - (s.cache.stats["records_created"] - s._stats_mark["records_created"])
    assert sum(made[1:]) > 0
    s.close()


def test_a_moving_frame_ends_the_records_work_of_the_one_before_and_errors_come_back():
    s = ViewportSession(room(), SETTINGS.with_(threads=2), "ilv", ILV, fraction=0.3, seed=2)
    cams = orbit_cameras(cam(48, 40), s.scene, 4, 45.0)
    s.step(cams[0])
    # the thread makes nothing here, so each moving frame has points to hand over (those the
    # frame before left uncovered, sampled again first)
    s.cache.create_deferred = lambda *args, **kwargs: 0
    s.step(cams[1])
    first = s._records_stop
    assert s._records_jobs and not first.is_set()
    s.step(cams[2])
    second = s._records_stop
    assert second is not first and first.is_set() and not second.is_set()
    s.close()
    assert second.is_set() and not s._records_jobs

    s = ViewportSession(room(), SETTINGS.with_(threads=2), "ilv", ILV, fraction=0.3, seed=2)
    s.step(cams[0])

    def boom(*args, **kwargs):
        raise RuntimeError("records thread failed")

    s.cache.create_deferred = boom
    s.step(cams[1])
    with pytest.raises(RuntimeError, match="records thread failed"):
        s._join_records()
    s.step(cams[2])
    s.close()  # logs the last failure, raises nothing


@pytest.mark.parametrize("method", ["rc", "ilv"])
def test_configure_keeps_the_caches_for_equal_settings_and_starts_them_again_for_new_ones(method):
    """The viewport re-reads its settings on every update (``ViewportSession.configure``): equal
    settings keep every cached point and record; new ones drop them, and the next frame is the one
    a fresh session with the new settings (same seed) computes."""
    c = cam(16, 12)
    moves = iter(orbit_cameras(c, room(), 4, 6.0)[1:])
    s = ViewportSession(room(), SETTINGS.with_(seed=5), method, ILV, fraction=0.25)
    for _ in range(4):
        s.step(c)
    points, cache, alive = s.points, s.cache, int(s.points.alive.sum())
    records = len(cache) if cache is not None else 0
    assert alive > 0 and (method == "rc" or records > 0)
    assert s.configure(SETTINGS.with_(seed=5), method, ILVSettings(gather_m=8, gather_n=16)) is False  # equal, not the same
    assert s.configure(s.settings) is False  # method and ILV settings default to the current ones
    assert s.points is points and int(points.alive.sum()) == alive and s.last_frame is not None
    assert s.cache is cache and (cache is None or len(cache) == records)
    assert s.step(c).stats["pixels"] == round(0.25 * 16 * 12)  # refinement goes on
    for new, ilv in [(SETTINGS.with_(seed=5, light_samples=3), ILV),
                     (SETTINGS.with_(seed=5, pixel_samples=2), ILV),
                     (SETTINGS.with_(seed=5), ILVSettings(gather_m=8, gather_n=16, max_radius_pixels=24.0))]:
        if method == "rc" and ilv is not ILV:
            continue  # the render cache alone has no ILV cache
        assert s.configure(new, method, ilv) is True
        assert s.settings == new and s.ilv_settings == ilv
        assert len(s.points) == 0 and s.last_frame is None
        if method == "ilv":
            assert s.cache is not cache and len(s.cache) == 0 and s.cache.settings == ilv
            assert s.cache.key != cache.key
        assert s.sample_settings.light_samples == new.light_samples * new.pixel_samples
        assert s.motion_settings.light_samples == new.light_samples
        moved = next(moves)  # (the same camera again would be refined as a still one)
        got = s.step(moved)
        fresh = ViewportSession(room(), new, method, ilv, fraction=0.25)
        want = fresh.step(moved)
        assert got.stats["pixels"] == 16 * 12  # a first picture again: every pixel
        np.testing.assert_array_equal(got.image, want.image)
        if method == "ilv":
            assert len(s.cache) == len(fresh.cache) > 0
        cache = s.cache
        fresh.close()
    # threads: a new count gets a new shading pool
    pool = s._pool
    assert s.configure(s.settings.with_(threads=2)) is True
    assert s._pool is not pool and pool._shutdown and s._pool._max_workers == 2
    assert np.isfinite(s.step(c).image).all()
    s.close()


def test_configure_applies_priority_and_refresh_settings_on_the_next_frame():
    """Dragging Edge / Noise Priority or the refresh settings keeps every point and record (they take
    effect on the next frame); any other change still starts the image again."""
    c = cam(16, 12)
    s = ViewportSession(room(), SETTINGS.with_(seed=5), "ilv", ILV, fraction=0.25)
    for _ in range(3):
        s.step(c)
    points, cache, alive, records = s.points, s.cache, int(s.points.alive.sum()), len(s.cache)
    key = cache.key
    new = SETTINGS.with_(seed=5, priority_edges=0.7, priority_change=0.4)
    ilv = ILVSettings(gather_m=8, gather_n=16, refresh_age=2, refresh_per_frame=5)
    assert s.configure(new, "ilv", ilv) is True
    assert s.settings == new and s.ilv_settings == ilv and s.cache.settings == ilv
    assert s.points is points and int(points.alive.sum()) == alive and s.last_frame is not None
    assert s.cache is cache and len(cache) == records and cache.key == key
    assert s.step(c).stats["pixels"] == round(0.25 * 16 * 12)  # refinement goes on, no first picture
    assert s.configure(new.with_(light_samples=3), "ilv", ilv) is True
    assert len(s.points) == 0 and s.last_frame is None and s.cache is not cache and len(s.cache) == 0
    s.close()


# -- accumulation and the edge-aware holes (issue 14) --------------------------------------------
def test_an_orbit_keeps_accumulating_into_the_points_that_stay_in_view():
    """A moving camera's samples average into the points they land on (``PointCache.accumulate``), so
    what stays in view keeps converging: by the end most shown points hold more than one sample."""
    c = cam(32, 24)
    s = ViewportSession(room(), SETTINGS, "rc", fraction=0.25, seed=2)
    cams = orbit_cameras(c, s.scene, 12, 12.0)
    taken = []
    for cm in cams:
        r = s.step(cm)
        taken.append(r.stats["accumulated"] / r.stats["pixels"])
    assert taken[0] == 0.0  # the first picture: nothing to average into
    assert min(taken[1:]) > 0.3  # measured 0.45-0.6 (the rest: holes, silhouettes, new surfaces)
    from ilv_engine.render_cache.reproject import reproject

    shown = reproject(s.points, cams[-1], view=s.view_id + 1).point
    n = s.points.samples[shown[shown >= 0]]
    # without it every moving frame's sample is a new point of one sample (n > 1 nowhere)
    assert np.median(n) >= 2 and (n > 1).mean() > 0.4, ((n > 1).mean(), n.mean())
    assert (s.points.m2[shown[shown >= 0]][n > 1] > 0).mean() > 0.5  # the noise of their samples
    s.close()


def test_holes_get_their_surface_and_the_unfilled_ones_the_samples_first(monkeypatch):
    """Every frame traces the surface each pixel shows (``gbuffer.primary_gbuffer``; a still view
    reuses its own), and the fill takes colour from it; holes no point of their own surface reaches
    (``frame.unfilled``) get priority 1 and samples."""
    import ilv_engine.session as session_module

    traced = []
    real = session_module.primary_gbuffer

    def spy(ctx, camera, object_index, threads=1):
        traced.append(camera)
        return real(ctx, camera, object_index, threads)

    monkeypatch.setattr(session_module, "primary_gbuffer", spy)
    from ilv_engine.camera import project

    c = cam(40, 32)
    s = ViewportSession(room(), SETTINGS, "rc", fraction=1.0, seed=4)
    chosen = []
    shade = s._shade
    monkeypatch.setattr(s, "_shade", lambda camera, idx, *a, **k: chosen.append(idx) or shade(camera, idx, *a, **k))
    s.step(c)
    s.step(c)
    assert len(traced) == 1  # the still view's second frame reuses the first one's
    # a region of 12 x 12 pixels loses its points (as a disocclusion does): its inner pixels are
    # farther than the 7x7 filter reaches from every point
    px, py, _ = project(c, s.points.position)
    s.points.alive &= ~((px >= 10) & (px < 22) & (py >= 10) & (py < 22))
    moved = orbit_cameras(c, s.scene, 2, 0.5)[1]
    s.step(moved, fraction=0.02)
    assert len(traced) == 2 and traced[-1] is moved
    frame, idx = s.last_frame, chosen[-1]
    assert frame.empty.mean() < session_module.SPARSE_FRAME
    unfilled = frame.unfilled
    assert unfilled.sum() >= 16 and not (unfilled & ~frame.empty).any()
    assert (s.last_priority[unfilled] == 1).all()
    holes = np.flatnonzero(unfilled)
    assert len(idx) == round(0.02 * 40 * 32) < len(holes) and np.isin(idx, holes).all()
    px, py, _ = project(moved, s.points.position)  # the region loses its points again ...
    s.points.alive &= ~((px >= 10) & (px < 22) & (py >= 10) & (py < 22))
    s.step(moved, fraction=0.2)  # ... and gets samples for every unfilled hole, and some more
    unfilled, idx = s.last_frame.unfilled, chosen[-1]
    assert 0 < unfilled.sum() < len(idx) and np.isin(np.flatnonzero(unfilled), idx).all()
    s.close()


def test_a_frames_samples_set_where_in_their_pixels_the_shown_values_lie():
    """``Frame.offset`` of the sampled pixels: where the point shown there projects in its pixel
    (the display filter weights by that true position); refinement moves a point to the mean of its
    samples' hits, so a still view's converged pixels sit near their centres."""
    from ilv_engine.camera import project
    from ilv_engine.render_cache.reproject import reproject

    c = cam(24, 20)
    s = ViewportSession(room(), SETTINGS, "rc", fraction=1.0, seed=6)
    s.step(c)
    off = s.last_frame.offset
    assert off.shape == (20, 24, 2) and (off >= 0).all() and (off < 1).all()
    assert np.abs(off - 0.5).mean() > 0.15  # one sample a pixel, anywhere in it (uniform: 0.25)
    for _ in range(30):
        s.step(c)
    off = s.last_frame.offset
    shown = reproject(s.points, c, view=s.view_id).point
    plain = (shown >= 0) & ~s.points.mixed[np.maximum(shown, 0)]
    px, py, _ = project(c, s.points.position[shown[plain]])
    ys, xs = np.nonzero(plain)
    np.testing.assert_allclose(off[plain], np.stack([px - xs, py - ys], axis=1), atol=1e-3)
    assert np.abs(off[plain] - 0.5).mean() < 0.1  # the mean of 30 hits all over the pixel
    s.close()


@pytest.mark.parametrize("surface_filter", [True, False])
def test_background_holes_show_the_world_itself(surface_filter):
    """A sparse first picture of a block under an image world (a checker of 2 x 2 texels a pixel):
    the background pixels left without a sample show what their ray sees, not a blur of the samples
    around them, through the surface fill (``surface_filter``) and through the hole fill alike."""
    from ilv_engine.environment import Environment
    from ilv_engine.render_cache.gbuffer import background_radiance
    from ilv_engine.textures.images import ImageTexture

    sc = SceneModel()
    sc.add_mesh(box((-0.3, -0.3, 0.0), (0.3, 0.3, 0.6)), sc.materials.add("grey", base_color=(0.5,) * 3), name="Block")
    ys, xs = np.mgrid[0:64, 0:128]
    px = np.where(((ys // 2 + xs // 2) % 2)[..., None] == 1, np.float32([2.0, 1.0, 0.5]), np.float32([0.1, 0.2, 0.4]))
    px = np.concatenate([px, np.ones((64, 128, 1))], axis=2).astype(np.float32)
    sc.environment = Environment.equirect(ImageTexture.from_pixels("sky", px.ravel(), 128, 64, is_float=True,
                                                                   srgb=False), 1.0)
    c = Camera.look_at((0.0, -2.0, 0.5), (0.0, 0.0, 0.3), fov_deg=60, width=32, height=24)
    s = ViewportSession(sc, SETTINGS, "ilv", ILV, fraction=0.1, seed=1, progressive=True, records_per_frame=4)
    s.display_filter = False  # (the pixel filter would blend each pixel with its neighbours)
    s.surface_filter = surface_filter
    try:
        image = s.step(c).image
        bg = ~(s._gbuffer[1].depth < np.inf) & ~_sampled(s, c)  # (a first picture: every other pixel a hole)
        assert bg.sum() > 100
        np.testing.assert_allclose(image[bg], background_radiance(s.ctx, c, bg), rtol=1e-6)
        assert image[bg].max() > 1.5 and image[bg].min() < 0.5  # (the checker: a blur would be in between)
    finally:
        s.close()


def _sampled(session, camera):
    """(H, W) bool: the pixels whose point this session's last frame stored (age 0, of its view)."""
    from ilv_engine.camera import project

    P = session.points
    new = P.alive & (P.age == 0)
    out = np.zeros((camera.height, camera.width), bool)
    x, y, _ = project(camera, P.position[new])
    ok = (x >= 0) & (x < camera.width) & (y >= 0) & (y < camera.height)
    out[y[ok].astype(int), x[ok].astype(int)] = True
    return out


def test_glass_pixels_are_filtered_where_the_range_term_holds_apart_what_they_show(monkeypatch):
    """Mirror and glass pixels show what lies beyond them, so their neighbours show other things: with
    the range term (which holds such steps apart) a moving view's few-sample glass pixels are filtered
    like any others, without it they are shown as they are (``keep``). Kept, a single sample of a light
    seen through glass stayed a firefly: on Sphere Flake 1's orbit (128 x 128, 8 % a frame,
    benchmarks/orbit_frames.py) filtering them took the mean relMSE from 0.153 to 0.096."""
    import ilv_engine.session as S

    sc = room()
    glass = sc.materials.add("glass", base_color=(1, 1, 1), transmission=1.0, ior=1.5, roughness=0.0)
    sc.add_mesh(box((0.2, 0.2, 0.3), (0.7, 0.7, 1.2)), glass, name="Glass")
    calls = []
    for name in ("surface_filter", "surface_fill"):
        real = getattr(S, name)

        def spy(image, count, surface, keep=None, *a, _real=real, **k):
            calls.append((np.array(keep), surface.object.copy(), k.get("tone")))
            return _real(image, count, surface, keep, *a, **k)
        monkeypatch.setattr(S, name, spy)
    cams = orbit_cameras(cam(48, 40), sc, 6, 10.0)
    for ranged in (True, False):
        calls.clear()
        s = ViewportSession(sc, SETTINGS, "rc", fraction=0.3, seed=0)
        s.range_term = ranged
        try:
            for c in cams:
                s.step(c)
            P = s.points
            glass_ids = set(np.unique(P.object[P.alive & P.delta]).tolist())
        finally:
            s.close()
        assert glass_ids, "no glass point was made"
        on_glass = [np.isin(obj, list(glass_ids)) for _, obj, _ in calls]
        assert all(g.any() for g in on_glass[1:])  # (the glass is in view)
        if ranged:
            assert all(np.isfinite(t[..., 1]).any() for _, _, t in calls[1:])
            assert not any(keep.any() for keep, _, _ in calls)  # (a closed room: no world either)
        else:
            assert all(t is None for _, _, t in calls)
            assert any(keep.any() for keep, _, _ in calls[1:])
            # (only glass: but for the silhouette pixels whose sample, off the pixel's centre, met the glass)
            assert all((keep & ~g).sum() <= 0.05 * keep.sum() for (keep, _, _), g in zip(calls, on_glass))


@pytest.mark.parametrize("clamp", [True, False])
def test_a_moving_frames_firefly_is_shown_clamped_and_kept_in_its_point(monkeypatch, clamp):
    """One sample of a moving frame a thousand times its neighbours (a rare path's light): with the
    firefly clamp (``render_cache.fireflies``) its pixel shows at most RATIO x its neighbourhood's
    brightest, without it the sample as it is; either way its point keeps the sample, so a still
    view converges to the unclamped mean."""
    import ilv_engine.session as S
    from ilv_engine.render_cache.fireflies import RATIO
    from ilv_engine.sampling import luminance

    real, planted = S.shade_samples, {}

    def spike(*a, **k):
        smp = real(*a, **k)
        if planted.get("armed") and len(smp.radiance):
            i = int(np.argmax(smp.object >= 0))  # a sample on a surface
            smp.radiance[i] *= 1000.0
            planted.update(armed=False, index=int(a[3][i]), value=smp.radiance[i].copy())
        return smp

    monkeypatch.setattr(S, "shade_samples", spike)
    cams = orbit_cameras(cam(48, 40), room(), 3, 4.0)
    s = ViewportSession(room(), SETTINGS, "rc", fraction=0.3, seed=2)
    s.display_filter = s.surface_filter = False  # (the image shown is the clamp's output)
    s.firefly_clamp = clamp
    try:
        s.step(cams[0])
        planted["armed"] = True
        result = s.step(cams[1])
        y, x = divmod(planted["index"], 48)
        shown = result.image[y, x]
        P = s.points
        kept = P.alive & np.all(np.isclose(P.radiance, planted["value"], rtol=1e-5), axis=1)
        assert kept.sum() == 1, "the point keeps its sample"
        others = luminance(result.image)
        others[y, x] = 0.0
        if clamp:
            assert result.stats["fireflies"] >= 1
            assert luminance(shown) <= RATIO * (others.max() + 0.01) * 1.0001
            assert luminance(shown) < 0.01 * luminance(planted["value"])
        else:
            assert result.stats["fireflies"] == 0
            np.testing.assert_allclose(shown, planted["value"], rtol=1e-5)
    finally:
        s.close()


def test_glass_points_of_older_views_vouch_for_no_firefly(monkeypatch):
    """The firefly clamp's neighbours leave out the mirror and glass points of older views (what they
    show has moved): in a moving view of a room with a glass block some shown pixels may not vouch;
    in a room without glass every sampled pixel may."""
    import ilv_engine.session as S

    seen = []
    real = S.clamp_fireflies

    def spy(image, count, radius, *a, vouch=None, **k):
        seen.append(None if vouch is None else np.array(vouch))
        return real(image, count, radius, *a, vouch=vouch, **k)

    monkeypatch.setattr(S, "clamp_fireflies", spy)
    with_glass = room()
    glass = with_glass.materials.add("glass", base_color=(1, 1, 1), transmission=1.0, ior=1.5, roughness=0.0)
    with_glass.add_mesh(box((0.2, 0.2, 0.3), (0.7, 0.7, 1.2)), glass, name="Glass")
    for sc, glassy in ((with_glass, True), (room(), False)):
        seen.clear()
        s = ViewportSession(sc, SETTINGS, "rc", fraction=0.3, seed=0)
        try:
            for c in orbit_cameras(cam(48, 40), sc, 5, 10.0):
                s.step(c)
        finally:
            s.close()
        if glassy:
            assert any(v is not None and not v.all() for v in seen[1:])
        else:
            assert all(v is None for v in seen)
