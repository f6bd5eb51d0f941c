"""The Embree tracer against a numpy Moller-Trumbore brute force."""
import numpy as np
import pytest

from ilv_engine import tracer as tracer_mod
from ilv_engine.tracer import Tracer, offset_distances, offset_origin


def brute_force(tris, o, d):
    """All ray/triangle pairs in float64: (t_hit with inf for misses, t_plane, u, v, edge margin, det ok)."""
    tris = np.asarray(tris, np.float64)
    o = np.asarray(o, np.float64)
    d = np.asarray(d, np.float64)
    v0, e1, e2 = tris[:, 0], tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    p = np.cross(d[:, None, :], e2[None])
    det = np.einsum("tk,rtk->rt", e1, p)
    ok_det = np.abs(det) > 1e-12
    inv = np.where(ok_det, 1.0 / np.where(ok_det, det, 1.0), 0.0)
    s = o[:, None, :] - v0[None]
    u = np.einsum("rtk,rtk->rt", s, p) * inv
    q = np.cross(s, e1[None])
    v = np.einsum("rk,rtk->rt", d, q) * inv
    t = np.einsum("tk,rtk->rt", e2, q) * inv
    margin = np.minimum(np.minimum(u, v), 1.0 - u - v)  # > 0 inside, < 0 outside
    hit = ok_det & (margin >= 0) & (t > 0)
    return np.where(hit, t, np.inf), np.where(ok_det, t, -1.0), u, v, margin


def closest(tris, o, d):
    """Closest hit per ray, plus a mask of rays whose answer is numerically unambiguous."""
    t_all, t_plane, u, v, margin = brute_force(tris, o, d)
    prim = np.argmin(t_all, axis=1)
    r = np.arange(len(o))
    t = t_all[r, prim]
    hit = np.isfinite(t)
    prim = np.where(hit, prim, -1)
    # robust: no triangle in front of the origin passes within 1e-4 (barycentric) of the ray,
    # and the closest hit is neither at the origin nor tied with the second closest
    near_edge = (t_plane > 0) & (np.abs(margin) < 1e-4)
    second = np.sort(t_all, axis=1)[:, 1]
    with np.errstate(invalid="ignore"):  # inf - inf for misses
        gap = second - t
    robust = ~near_edge.any(axis=1) & (~hit | ((t > 1e-3) & (gap > 1e-4 * np.maximum(1, t))))
    pi = np.maximum(prim, 0)
    return t, prim, u[r, pi], v[r, pi], hit, robust


def random_scene(rng, n_tris=60, n_rays=600):
    centers = rng.uniform(-1, 1, (n_tris, 1, 3))
    tris = (centers + rng.uniform(-0.5, 0.5, (n_tris, 3, 3))).astype(np.float32)
    o = rng.uniform(-2, 2, (n_rays, 3)).astype(np.float32)
    # aim most rays at the cloud so that many hit; lengths not 1 (t is in units of |dir|)
    target = rng.uniform(-1, 1, (n_rays, 3))
    d = target - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d *= rng.uniform(0.5, 2.0, (n_rays, 1))
    return tris, o, d.astype(np.float32)


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(7)
    tris, o, d = random_scene(rng)
    return tris, o, d, closest(tris, o, d)


def test_closest_hit_matches_brute_force(scene):
    tris, o, d, (t, prim, u, v, hit, robust) = scene
    assert robust.mean() > 0.8  # the comparison covers most rays
    assert 0.2 < hit[robust].mean() < 0.95  # both hits and misses are tested
    h = Tracer(tris, threads=1).intersect(o, d)
    r = robust
    np.testing.assert_array_equal(h.hit[r], hit[r])
    np.testing.assert_array_equal(h.prim[r], prim[r])
    rh = r & hit
    np.testing.assert_allclose(h.t[rh], t[rh], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(h.u[rh], u[rh], atol=1e-4)
    np.testing.assert_allclose(h.v[rh], v[rh], atol=1e-4)
    rm = r & ~hit
    assert np.all(np.isinf(h.t[rm])) and np.all(h.prim[rm] == -1)
    assert h.t.dtype == np.float32 and h.prim.dtype == np.int32


def test_first_hits_are_intersect_s_hits(scene):
    """``first_hits`` (the G-buffer's primary rays: Embree's arrays, no copies): intersect's t and prim
    where a ray hits, prim -1 where it misses, counted as traced; an empty scene: every prim -1."""
    tris, o, d, _ = scene
    tr = Tracer(tris, threads=1)
    h = tr.intersect(o, d)
    before = tr.rays_traced
    t, prim = tr.first_hits(o, d)
    assert tr.rays_traced == before + len(o)
    np.testing.assert_array_equal(prim, h.prim)
    np.testing.assert_array_equal(t[h.hit], h.t[h.hit])
    empty = Tracer(np.zeros((0, 3, 3), np.float32)).first_hits(o, d)[1]
    assert empty.shape == (len(o),) and (empty == -1).all()


def test_intersect_respects_tmax(scene):
    tris, o, d, (t, prim, u, v, hit, robust) = scene
    tr = Tracer(tris, threads=1)
    sel = np.nonzero(robust & hit)[0]
    short = tr.intersect(o[sel], d[sel], tmax=(0.9 * t[sel]).astype(np.float32))
    assert not short.hit.any()
    longer = tr.intersect(o[sel], d[sel], tmax=(1.1 * t[sel]).astype(np.float32))
    np.testing.assert_array_equal(longer.prim, prim[sel])


def test_occlusion_with_tmax(scene):
    tris, o, d, (t, prim, u, v, hit, robust) = scene
    tr = Tracer(tris, threads=1)
    hs, ms = np.nonzero(robust & hit)[0], np.nonzero(robust & ~hit)[0]
    assert not tr.occluded(o[hs], d[hs], (0.9 * t[hs]).astype(np.float32)).any()
    assert tr.occluded(o[hs], d[hs], (1.1 * t[hs]).astype(np.float32)).all()
    assert tr.occluded(o[hs], d[hs], np.full(len(hs), np.inf, np.float32)).all()
    assert not tr.occluded(o[ms], d[ms], np.full(len(ms), np.inf, np.float32)).any()
    assert not tr.occluded(o[ms], d[ms], np.full(len(ms), 1e6, np.float32)).any()


def test_single_triangle_hand_case():
    tri = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], np.float32)
    tr = Tracer(tri, threads=1)
    o = np.array([[0.2, 0.3, 2.0], [0.2, 0.3, -2.0], [0.8, 0.8, 2.0], [0.2, 0.3, 2.0]], np.float32)
    d = np.array([[0, 0, -1], [0, 0, 0.5], [0, 0, -1], [0, 0, 1]], np.float32)
    h = tr.intersect(o, d)
    np.testing.assert_array_equal(h.prim, [0, 0, -1, -1])
    np.testing.assert_allclose(h.t[:2], [2.0, 4.0], rtol=1e-6)  # t in units of |dir|
    np.testing.assert_allclose(h.u[:2], [0.2, 0.2], atol=1e-6)
    np.testing.assert_allclose(h.v[:2], [0.3, 0.3], atol=1e-6)
    assert np.isinf(h.t[2:]).all()


def test_empty_scene():
    tr = Tracer(np.zeros((0, 3, 3), np.float32))
    o = np.zeros((5, 3), np.float32)
    d = np.tile(np.array([0, 0, 1], np.float32), (5, 1))
    h = tr.intersect(o, d)
    assert h.prim.shape == (5,) and (h.prim == -1).all() and np.isinf(h.t).all()
    assert not h.hit.any()
    occ = tr.occluded(o, d, np.full(5, 10.0, np.float32))
    assert occ.shape == (5,) and not occ.any()
    assert Tracer(np.zeros((0, 3, 3), np.float32)).intersect(o[:0], d[:0]).t.shape == (0,)


def test_offset_origin_moves_to_requested_side():
    rng = np.random.default_rng(3)
    n = 2000
    normal = rng.normal(size=(n, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    scale = 10.0 ** rng.uniform(-2, 3, (n, 1))
    points = (rng.uniform(-1, 1, (n, 3)) * scale).astype(np.float32)
    toward = rng.normal(size=(n, 3))
    normal[:10] = (0, 0, 1)  # exactly tangent directions: the +normal side
    toward[:10, 2] = 0
    normal, toward = normal.astype(np.float32), toward.astype(np.float32)
    new = offset_origin(points, normal, toward)
    assert new.dtype == np.float32
    dist = np.einsum("ij,ij->i", new.astype(np.float64) - points.astype(np.float64), normal.astype(np.float64))
    side = np.sign(np.einsum("ij,ij->i", normal.astype(np.float64), toward.astype(np.float64)))
    assert np.all(side[:10] == 0) and np.all(side[10:] != 0)
    side[:10] = 1.0
    assert np.all(np.sign(dist) == side)
    moved = np.linalg.norm(new.astype(np.float64) - points, axis=1)
    # the offset scales with the coordinates' magnitude along the normal (issue 19: not with the
    # distance from the origin alone): at least that of the point itself (its float spacing is
    # ~6e-8 |p|), at most that of the largest in the batch
    own = offset_distances(points, normal).astype(np.float64)
    assert np.all(own >= 1e-4 + tracer_mod.OFFSET_ALONG_NORMAL * np.abs(normal * points).sum(axis=1))
    batch = own.max()
    assert np.all(moved <= 1.01 * batch)
    assert np.all(np.abs(dist) >= 0.5 * own)  # well off the plane, not rounded back onto it
    # moved along the normal only
    np.testing.assert_allclose(np.abs(dist), moved, rtol=1e-3, atol=1e-3 * own.min())


def test_offset_origin_prevents_self_hits_far_from_origin():
    rng = np.random.default_rng(4)
    for offset in (0.0, 1000.0):
        tri = (np.array([[[-1, -1, 0.3], [2, -1, -0.2], [0, 2, 0.1]]]) * 5 + offset).astype(np.float32)
        tr = Tracer(tri, threads=1)
        n = 3000
        b = rng.dirichlet([1, 1, 1], n)
        p = (b @ tri[0].astype(np.float64)).astype(np.float32)
        ng = np.cross(tri[0, 1] - tri[0, 0], tri[0, 2] - tri[0, 0]).astype(np.float64)
        ng /= np.linalg.norm(ng)
        d = rng.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = offset_origin(p, np.tile(ng.astype(np.float32), (n, 1)), d.astype(np.float32))
        assert not tr.intersect(o, d.astype(np.float32)).hit.any()
        # straight back towards the plane the moved origin finds its own triangle, just the offset away
        side = np.where(d @ ng < 0, -1.0, 1.0)
        back = (-side[:, None] * ng[None]).astype(np.float32)
        h = tr.intersect(o, back)
        assert h.hit.all()
        own = offset_distances(p, np.tile(ng.astype(np.float32), (n, 1))).astype(np.float64)
        assert np.all(h.t <= 1.01 * own.max()) and np.all(h.t >= 0.5 * own)
        # and, independently of the formula: at least 1e-4, at most 1e-4 + 48 float32 steps of the
        # largest coordinate (16-32 steps across the surface times up to sqrt(3), 2 of the hit distance)
        steps = np.spacing(np.abs(p).max(axis=1).astype(np.float32)).astype(np.float64)
        assert np.all(h.t >= 0.5e-4) and np.all(h.t <= 1.01 * (1e-4 + 48 * steps.max()))


@pytest.mark.parametrize("threads", [2, 3, 7])
def test_a_split_batch_equals_one_thread(monkeypatch, threads):
    rng = np.random.default_rng(11)
    tris, o, d = random_scene(rng, n_tris=80, n_rays=10001)  # odd count: unequal parts
    assert len(o) // tracer_mod._MIN_PART == 4  # at most four parts of at least _MIN_PART rays
    parts = min(threads, 4)
    one = Tracer(tris, threads=1)
    two = Tracer(tris, threads=threads)
    submitted = []
    pool = tracer_mod._pool()

    class Counting:
        def submit(self, fn, *args):
            submitted.append(args)
            return pool.submit(fn, *args)

    monkeypatch.setattr(tracer_mod, "_pool", lambda: Counting())
    h1, h2 = one.intersect(o, d), two.intersect(o, d)
    assert len(submitted) == parts - 1  # the split path ran: the first part on this thread
    assert submitted[-1][1] == len(o) and all(b - a >= tracer_mod._MIN_PART for a, b in submitted)
    for a in ("t", "prim", "u", "v"):
        np.testing.assert_array_equal(getattr(h1, a), getattr(h2, a))
    tmax = (rng.uniform(0, 4, len(o))).astype(np.float32)
    occ1, occ2 = one.occluded(o, d, tmax), two.occluded(o, d, tmax)
    assert len(submitted) == 2 * (parts - 1)
    np.testing.assert_array_equal(occ1, occ2)
    # and per-ray tmax survives the split: compare with the closest hit
    expect = h1.t < tmax
    clear = np.abs(h1.t - tmax) > 1e-3
    np.testing.assert_array_equal(occ2[clear], expect[clear])
    sh = two.intersect(o, d, tmax=tmax)
    np.testing.assert_array_equal(sh.hit[clear], expect[clear])
    assert 0.2 < expect.mean() < 0.8
    two.intersect(o[:2 * tracer_mod._MIN_PART - 1], d[:2 * tracer_mod._MIN_PART - 1])
    assert len(submitted) == 3 * (parts - 1)  # a small batch: one thread
    assert two.rays_traced == 3 * len(o) + 2 * tracer_mod._MIN_PART - 1


def test_the_default_thread_count_is_the_machine_s(monkeypatch):
    monkeypatch.setattr(tracer_mod.os, "cpu_count", lambda: 5)
    assert Tracer(np.zeros((0, 3, 3), np.float32)).threads == 5
    assert Tracer(np.zeros((0, 3, 3), np.float32), threads=3).threads == 3
