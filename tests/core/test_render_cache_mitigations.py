"""The render cache's mitigations of issue 16: edge and change priority (render_cache/priority.py,
points.py) and the ILV record refresh of a still view (ilv/refresh.py, the session's use of it)."""
import copy

import numpy as np
import pytest

from ilv_engine.camera import generate_rays, orbit_cameras
from ilv_engine.ilv import ILVCache, ILVSettings
from ilv_engine.ilv.refresh import due, refresh_records
from ilv_engine.integrator import RenderContext
from ilv_engine.render_cache.points import PointCache, relative_change
from ilv_engine.render_cache.priority import priority_image
from ilv_engine.render_cache.reproject import reproject
from ilv_engine.sampling import luminance
from ilv_engine.scene import Camera
from ilv_engine.session import ViewportSession
from ilv_engine.surface import repeat_surface, surface_at
from oracles import render_cache as oracle
from test_session import ILV, SETTINGS, cam, room

W, H = 16, 12


def step_frame(normal_right=(0.0, 0.0, 1.0), z_right=0.0, obj_right=0):
    """A frame of points on the plane z = 0 seen from above, the right half (x >= 8) moved to
    z = ``z_right`` with normal ``normal_right`` and object id ``obj_right`` (the left half: 0)."""
    c = Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), width=W, height=H, fov_deg=40)
    xs, ys = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    o, d = generate_rays(c, xs.ravel(), ys.ravel())
    right = xs.ravel() >= W // 2
    z = np.where(right, z_right, 0.0)
    t = (z - o[:, 2]) / d[:, 2]
    pts = (o + d * t[:, None]).astype(np.float32)
    nrm = np.where(right[:, None], np.asarray(normal_right, np.float32), np.float32([0, 0, 1]))
    pc = PointCache(2 * W * H)
    pc.add(pts, np.ones((W * H, 3), np.float32), obj=np.where(right, obj_right, 0), normal=nrm)
    pc.grow_older(amount=51)  # age 0.2 everywhere
    return pc, reproject(pc, c)


@pytest.mark.parametrize("kind", ["depth", "normal", "object"])
def test_edges_raise_the_priority_along_the_step_only(kind):
    args = {"depth": dict(z_right=1.0), "normal": dict(normal_right=(0.6, 0.0, 0.8)), "object": dict(obj_right=1)}
    pc, f = step_frame(**args[kind])
    assert (f.point >= 0).all()
    off = priority_image(f, use_weight=False, points=pc)
    on = priority_image(f, use_weight=False, edges=0.7, points=pc)
    np.testing.assert_allclose(off, 0.2, rtol=1e-5)
    edge = np.zeros((H, W), bool)
    edge[:, W // 2 - 1:W // 2 + 1] = True  # the two columns either side of the step
    assert (on[edge] == np.float32(0.7)).all()
    np.testing.assert_array_equal(on[~edge], off[~edge])
    # the oracle agrees, with and without the points (without them: depth edges only)
    np.testing.assert_array_equal(on, oracle.priority_image(f, use_weight=False, edges=0.7, points=pc))
    depth_only = priority_image(f, use_weight=False, edges=0.7)
    np.testing.assert_array_equal(depth_only, oracle.priority_image(f, use_weight=False, edges=0.7))
    assert (depth_only[edge] == np.float32(0.7)).all() == (kind == "depth")


def test_change_raises_the_priority_where_a_point_changed():
    pc, f = step_frame()
    f.change[3, 4], f.change[7, 10] = 0.25, 3.0  # clipped to 1
    p = priority_image(f, use_weight=False, change=0.5)
    assert p[3, 4] == pytest.approx(0.2 + 0.5 * 0.25, rel=1e-6)
    assert p[7, 10] == pytest.approx(0.7, rel=1e-6)
    rest = np.ones((H, W), bool)
    rest[3, 4] = rest[7, 10] = False
    np.testing.assert_allclose(p[rest], 0.2, rtol=1e-5)
    np.testing.assert_array_equal(priority_image(f, use_weight=False), priority_image(f, use_weight=False, change=0.0))
    np.testing.assert_array_equal(p, oracle.priority_image(f, use_weight=False, change=0.5))


def test_points_keep_their_last_change():
    old = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0], [2.0, 2.0, 2.0]], np.float32)
    new = np.array([[1.5, 1.5, 1.5], [0.1, 0.1, 0.1], [2.0, 2.0, 2.0]], np.float32)
    np.testing.assert_allclose(relative_change(new, old), [0.5 / 1.01, 0.1 / 0.01, 0.0], rtol=1e-5)
    np.testing.assert_array_equal(relative_change(new, old, np.array([True, False, True]))[1], 0.0)
    pc = PointCache(8)
    slots = pc.add(np.zeros((3, 3), np.float32), old, view=4, change=np.float32([0.1, 0.2, 0.3]))
    np.testing.assert_array_equal(pc.change[slots], np.float32([0.1, 0.2, 0.3]))
    # a still view's sample: the change against the running mean its pixel showed
    pc.accumulate(slots, 4, True, np.float32([0, 0, -5]), np.zeros((3, 3), np.float32), new, np.ones(3, np.float32))
    np.testing.assert_allclose(pc.change[slots], relative_change(new, old), rtol=1e-6)


def test_priority_with_both_mitigations_matches_its_oracle(rng):
    sc = room()
    c = Camera.look_at((0.0, -0.95, 1.0), (0.0, 1.0, 0.7), fov_deg=70, width=40, height=30)
    cams = orbit_cameras(c, sc, 6, 25.0)
    s = ViewportSession(sc, SETTINGS.with_(priority_edges=0.5, priority_change=1.0), "ilv", copy.deepcopy(ILV),
                        fraction=0.15, seed=3)
    for cm in cams[:5]:
        s.step(cm)
    assert (s.points.change[s.points.alive] > 0).any()
    assert len(np.unique(s.points.object[s.points.alive])) >= 2  # the room and the block
    frame = reproject(s.points, cams[5], view=s.view_id + 1)
    frame.point[rng.random(frame.point.shape) < 0.2] = -1
    for still in (False, True):
        for kw in (dict(edges=0.5), dict(change=1.0), dict(edges=0.3, change=0.7)):
            a = priority_image(frame, True, still, points=s.points, **kw)
            b = oracle.priority_image(frame, True, still, points=s.points, **kw)
            np.testing.assert_array_equal(a, b, err_msg=f"{kw} still={still}")
    s.close()


# -- the record refresh (ilv/refresh.py) --------------------------------------------------------
def records_at_one_point(k, gather=(4, 8)):
    """An ILV cache of ``k`` records all at the same floor point of the test room (each its own gather)."""
    sc = room()
    ctx = RenderContext.build(sc)
    cache = ILVCache(ctx, SETTINGS, ILVSettings(gather_m=gather[0], gather_n=gather[1]))
    o = np.float32([[0.5, -0.6, 1.2]])
    d = np.float32([[0.0, 0.3, -1.0]])
    hits = ctx.tracer.intersect(o, d)
    s = surface_at(ctx, o, d, hits)
    assert len(s.p) == 1 and abs(s.p[0, 2]) < 1e-4  # on the floor
    return cache, cache.create(repeat_surface(s, 0, 1, k), np.random.default_rng(1))


def test_refresh_lowers_a_records_noise_like_one_over_its_gathers():
    cache, ids = records_at_one_point(160)
    rec = cache.records
    radius = rec.radius[ids].copy()
    assert (rec.gathers[ids] == 1).all()
    e1 = luminance(rec.irradiance[ids])
    rng = np.random.default_rng(2)
    for gathers in (2, 3, 4):
        assert refresh_records(cache, ids, rng) == len(ids)
        assert (rec.gathers[ids] == gathers).all()
        ratio = luminance(rec.irradiance[ids]).var() / e1.var()
        # 1 / gathers (a replacement instead of a running mean stays near 1)
        assert 0.6 < ratio * gathers < 1.5, (gathers, ratio)
    e4 = luminance(rec.irradiance[ids])
    assert abs(e4.mean() - e1.mean()) < 3 * np.sqrt(e1.var() / len(ids))  # the same mean
    assert (rec.radius[ids] <= radius).all()
    norms = np.linalg.norm(rec.light_vector[ids], axis=1)
    np.testing.assert_allclose(norms, 1.0, rtol=1e-5)
    assert np.isfinite(rec.change_rate[ids]).all()


def test_due_takes_the_used_old_records_oldest_first():
    cache, ids = records_at_one_point(6, (2, 4))
    rec = cache.records
    rec.created[ids] = [5, 1, 9, 3, 2, 8]
    cache.frame = 10
    used = np.array([True, True, True, True, False, True])
    np.testing.assert_array_equal(due(cache, used, 2, 3), [1, 3, 0])  # 4 is unused, 2 too young
    cache.forget([1])
    np.testing.assert_array_equal(due(cache, used, 2, 10), [3, 0, 5])


@pytest.mark.parametrize("refresh_age", [0, 2])
def test_a_still_view_refreshes_its_records_only_with_the_setting(refresh_age):
    st = ILVSettings(gather_m=8, gather_n=16, refresh_age=refresh_age, refresh_per_frame=6)
    s = ViewportSession(room(), SETTINGS, "ilv", st, fraction=0.2, seed=4)
    c = cam()
    s.step(c)
    n0 = len(s.cache)
    for _ in range(8):
        s.step(c)
    g = s.cache.records.gathers
    assert s.cache.frame == 9  # the session counts its frames in the records' ``created``
    if refresh_age == 0:
        assert (g == 1).all()
    else:
        refreshed = int((g - 1).sum())
        assert refreshed > 0 and refreshed <= 6 * 8
        assert (g[:n0] > 1).sum() > 0  # records of the first frame, used by the still ones
    s.close()


def test_refresh_keeps_the_radius_unless_the_new_gather_sees_a_nearer_wall():
    """Keeping the smaller radius on every refresh made it the minimum over k noisy gathers (the
    mean fell 15 % in 8 refreshes of 4 x 8 gathers): the radius stays unless clearly smaller."""
    cache, ids = records_at_one_point(48)
    cache.set_camera(cam())
    rec = cache.records
    radius = rec.radius[ids].copy()
    rng = np.random.default_rng(5)
    for _ in range(6):
        assert refresh_records(cache, ids, rng) == len(ids)
    np.testing.assert_array_equal(rec.radius[ids], radius)
    rec.radius[ids] = 4 * radius  # more than this point's gathers allow: as if a wall had come near
    refresh_records(cache, ids, rng)
    assert (rec.radius[ids] < 2 * radius).all()


def test_refresh_weights_the_light_vectors_by_what_each_gather_saw():
    cache, ids = records_at_one_point(8)
    rec = cache.records
    assert not cache.ctx.materials.spec_on[rec.material[ids]].any()  # diffuse: D is E's direction
    u = np.float32([0.6, 0.0, 0.8])
    rec.light_vector[ids] = u
    rec.irradiance[ids] *= 1000.0  # the old gather saw (much) more light: its direction wins
    refresh_records(cache, ids, np.random.default_rng(6))
    assert (rec.light_vector[ids] @ u > 0.999).all()
    np.testing.assert_allclose(np.linalg.norm(rec.light_vector[ids], axis=1), 1.0, rtol=1e-5)


def test_a_stopped_refresh_ends_before_its_next_batch():
    import threading

    cache, ids = records_at_one_point(6, (2, 4))
    stop = threading.Event()
    stop.set()
    assert refresh_records(cache, ids, np.random.default_rng(1), stop=stop, batch=2) == 0
    assert (cache.records.gathers[ids] == 1).all()
    assert refresh_records(cache, ids, np.random.default_rng(1), stop=threading.Event(), batch=2) == 6


def test_the_refresh_settings_are_not_in_the_ilv_cache_key():
    sc = room()
    ctx = RenderContext.build(sc)
    st = ILVSettings(gather_m=4, gather_n=8)
    cache = ILVCache(ctx, SETTINGS, st)
    toggled = ILVSettings(gather_m=4, gather_n=8, refresh_age=3, refresh_per_frame=7)
    assert ILVCache.key_for(sc, SETTINGS, toggled) == cache.key
    again = ILVCache.reuse_or_new(cache, ctx, SETTINGS, toggled)
    assert again is cache and cache.settings == toggled
    assert ILVCache.key_for(sc, SETTINGS, ILVSettings(gather_m=4, gather_n=16)) != cache.key


def slow_refresh(monkeypatch, seconds):
    """refresh_records replaced by one that takes ``seconds`` and counts the records it was given."""
    import time

    import ilv_engine.ilv.refresh as refresh_module

    given = []

    def slow(cache, ids, rng, cancel=None, stop=None, batch=None):
        time.sleep(seconds)
        given.append(len(ids))
        return len(ids)

    monkeypatch.setattr(refresh_module, "refresh_records", slow)
    return given


def test_refresh_time_is_neither_shading_time_nor_over_the_frame_budget(monkeypatch):
    given = slow_refresh(monkeypatch, 0.25)
    st = ILVSettings(gather_m=4, gather_n=8, refresh_age=1, refresh_per_frame=1000)
    s = ViewportSession(room(), SETTINGS, "ilv", st, fraction=0.2, seed=4)
    c = cam()
    for _ in range(4):
        res = s.step(c)
    assert given and res.stats["pixels"] > 0
    assert s._sec_per_pixel * res.stats["pixels"] < 0.25  # the refresh's sleep is not in a pixel's cost
    assert s._overhead_s < 0.25
    given.clear()
    for _ in range(3):  # with a frame budget the frame's shading has used: no time left to refresh
        s.step(c, budget_ms=1.0)
    assert not given
    s.close()


def test_with_a_records_thread_the_refresh_runs_there_and_a_move_stops_it():
    st = ILVSettings(gather_m=8, gather_n=16, refresh_age=1, refresh_per_frame=4)
    s = ViewportSession(room(), SETTINGS.with_(threads=2), "ilv", st, fraction=0.2, seed=4)
    c = cam()
    for _ in range(5):
        s.step(c)
    job = s._refresh._job
    s._join_records()
    assert job is not None and job.done() and int((s.cache.records.gathers - 1).sum()) > 0
    s.step(c)
    stop = s._refresh._stop
    moved = orbit_cameras(c, room(), 2, 10.0)[1]
    s.step(moved)
    assert stop.is_set()  # the camera moved: the running refresh ends after its batch
    s.close()
