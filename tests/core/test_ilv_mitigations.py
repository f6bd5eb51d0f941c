"""The ILV cache's mitigations of the irradiance cache's failures (issue 16), each on a constructed
case that shows the failure, with the flag on and off (``ILVSettings``):

* ``neighbour_clamping`` (Krivanek et al. 2006): r_i <= r_j + |x_i - x_j| between neighbours;
* ``clamp_extrapolation``: gradient-extrapolated E kept within the valid records' own E range;
* ``leak_guard``: an occlusion ray between the query point and each valid record;
* the screen-space spacing's "off": ``min_radius_pixels=0``, ``max_radius_pixels=1e9``.
"""
import warnings

import numpy as np
import pytest

from core_util import build, quad, surface_below
from ilv_engine import methods
from ilv_engine.ilv import ILVCache, ILVSettings
from ilv_engine.ilv import lookup as interpolation
from ilv_engine.ilv.criteria import Criteria, spatial_weight_rate
from ilv_engine.ilv.lookup import Lookup
from ilv_engine.ilv.records import compute, pixel_footprint, validity_radius
from ilv_engine.ilv.spatial import SpatialIndex
from ilv_engine.integrator import Surface
from ilv_engine.scene import POINT, Camera, SceneModel
from ilv_engine.settings import RenderSettings

DIFFUSE, GLOSSY = 0, 1


@pytest.fixture(scope="module")
def plane():
    sc = SceneModel()
    sc.materials.add("diffuse", base_color=(0.6, 0.5, 0.4), specular=0.0)
    sc.materials.add("glossy", base_color=(0.5, 0.5, 0.5), roughness=0.3, specular=0.5)
    sc.add_mesh(quad((0, 0, 0), (2, 0, 0), (0, 2, 0)), 0)
    return build(sc)


@pytest.fixture(scope="module")
def rooms():
    """test_ilv_thin_wall's scene: two halves of a room split at x = 0 by a zero-thickness wall, the
    point light on the +x side only: the -x floor's indirect light is exactly 0."""
    sc = SceneModel()
    m = sc.materials.add("white", base_color=(0.8, 0.8, 0.8), specular=0.0)
    sc.materials.add("glossy", base_color=(0.8, 0.8, 0.8), roughness=0.3, specular=0.5)
    sc.add_mesh(quad((0, 0, 0), (2, 0, 0), (0, 1, 0)), m, name="Floor")
    sc.add_mesh(quad((0, 0, 1), (0, 1, 0), (2, 0, 0)), m, name="Ceiling")
    sc.add_mesh(quad((0, 0, 0.5), (0, 1, 0), (0, 0, 0.5)), m, name="Wall")
    sc.lights.add(POINT, position=(1.0, 0.0, 0.5), power=(100.0,) * 3, radius=0.0)
    return build(sc)


def cache_of(ctx, **kw):
    return ILVCache(ctx, RenderSettings(threads=1), ILVSettings(**kw))


def fields(position, radius, material=DIFFUSE, irradiance=(1, 1, 1), gradient=None):
    p = np.asarray(position, np.float32).reshape(-1, 3)
    n = len(p)

    def rows(v, shape):
        return np.broadcast_to(np.asarray(v, np.float32), (n,) + shape).copy()

    return {"position": p, "normal": rows((0, 0, 1), (3,)), "sigma": rows((0, 0, 1), (3,)),
            "light_vector": rows((0, 0, 1), (3,)), "irradiance": rows(irradiance, (3,)),
            "gradient": rows(np.zeros((3, 3)) if gradient is None else gradient, (3, 3)),
            "caustic": rows((0, 0, 0), (3,)), "glossy_magnitude": rows((1, 1, 1), (3,)),
            "d_avg": rows(radius, ()), "radius": rows(radius, ()), "curvature": np.zeros(n, np.float32),
            "material": rows(material, ()).astype(np.int32), "created": np.zeros(n, np.int32),
            "uses": np.zeros(n, np.int32)}


def surface(p, mat=DIFFUSE):
    p = np.asarray(p, np.float32).reshape(-1, 3)
    n = len(p)
    nrm = np.tile(np.array([0, 0, 1], np.float32), (n, 1))
    return Surface(p, nrm, nrm.copy(), nrm.copy(), nrm.copy(), np.full(n, mat, np.int32), nrm.copy(),
                   np.zeros(n, np.int32))


# -- neighbour clamping ---------------------------------------------------------------------------
SMALL, LARGE, LONE = (0.0, 0.0, 0.0), (0.3, 0.0, 0.0), (1.5, 1.5, 0.0)


@pytest.mark.parametrize("order", ["small first", "large first", "one batch"])
@pytest.mark.parametrize("material", [DIFFUSE, GLOSSY])
def test_neighbour_clamping_shrinks_a_large_record_next_to_a_small_one(plane, order, material):
    """A record of radius 1 at 0.3 m from one of radius 0.05 gets 0.05 + 0.3 (whichever came first);
    an isolated record keeps its radius; the shrunk record no longer counts beyond its new radius in
    either index (diffuse: spatial, glossy: the icosahedron's)."""
    expect = {}
    for clamp in (False, True):
        cache = cache_of(plane, neighbour_clamping=clamp)
        batches = {"small first": [[SMALL], [LARGE, LONE]], "large first": [[LARGE, LONE], [SMALL]],
                   "one batch": [[SMALL, LARGE, LONE]]}[order]
        radius = {SMALL: 0.05, LARGE: 1.0, LONE: 0.2}
        ids = {}
        for batch in batches:
            for pos, i in zip(batch, cache.insert(fields(batch, [radius[p] for p in batch], material))):
                ids[pos] = i
        r = cache.records.radius
        expect[clamp] = (r[ids[SMALL]], r[ids[LARGE]], r[ids[LONE]])
        look = cache.lookup(surface([(0.9, 0.0, 0.0)], material))  # inside the old sphere of LARGE only
        expect[clamp] += ((look.glossy_count if material == GLOSSY else look.count)[0],)
    np.testing.assert_allclose(expect[False][:3], (0.05, 1.0, 0.2), rtol=1e-6)
    np.testing.assert_allclose(expect[True][:3], (0.05, 0.35, 0.2), rtol=1e-6)
    assert expect[False][3] == 1 and expect[True][3] == 0


def test_neighbour_clamping_keeps_the_world_minimum(plane):
    cache = cache_of(plane, neighbour_clamping=True, min_radius=0.05)
    floor = 0.05 * cache.diagonal
    ids = cache.insert(fields([SMALL, (0.01, 0, 0)], [0.01, 0.8]))  # 0.01 + 0.01 would be below the floor
    np.testing.assert_allclose(cache.records.radius[ids], [0.01, floor], rtol=1e-6)


def test_neighbour_clamping_ignores_forgotten_records(plane):
    cache = cache_of(plane, neighbour_clamping=True)
    gone = cache.insert(fields([SMALL], [0.05]))
    cache.forget(gone)
    ids = cache.insert(fields([LARGE], [1.0]))
    assert cache.records.radius[ids[0]] == pytest.approx(1.0)


def test_neighbour_clamping_candidates_without_a_scan():
    """``centres_within`` (the records whose centres lie in a new sphere, from the index's cells)
    finds exactly the pairs a full scan finds, each once: radii over six levels (queries whose box
    is a few cells and ones whose box is hundreds), points on both sides of the index's origin."""
    rng = np.random.default_rng(2)
    n, k = 4000, 40
    index = SpatialIndex(0.002, origin=(0.3, -0.2, 0.1))
    pos = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
    index.insert(np.arange(n), pos, np.exp(rng.uniform(np.log(0.004), np.log(0.25), n)))
    index.insert(np.arange(n, 2 * n), pos + 0.01, np.full(n, 0.01))  # a side table too
    centres = np.r_[pos, pos + 0.01].astype(np.float64)
    q_pos = rng.uniform(-1, 1, (k, 3))
    q_rad = np.exp(rng.uniform(np.log(0.01), np.log(0.6), k))
    q, r = index.snapshot().centres_within(q_pos, q_rad)
    got = set(zip(q.tolist(), r.tolist()))
    assert len(got) == len(q)
    d = np.linalg.norm(q_pos[:, None] - centres[None], axis=2)
    inside = set(zip(*np.nonzero(d < q_rad[:, None] * (1 - 1e-6))))
    assert len(inside) > 1000 and inside <= got
    assert got <= set(zip(*np.nonzero(d < q_rad[:, None] * (1 + 1e-4))))


# -- extrapolation clamp --------------------------------------------------------------------------
def test_clamp_extrapolation_keeps_e_within_the_records_range(plane):
    """Two records E = 1 and 2 with a steep gradient along x (+4 / m in red, -4 / m in blue): beyond
    them the extrapolated E overshoots the range [1, 2] the records measured (red) and undershoots it
    (blue); with the clamp each record's extrapolation stays in that range, and E is exactly the
    weighted mean of the clamped extrapolations."""
    grad = np.zeros((3, 3))
    grad[0, 0], grad[2, 0] = 4.0, -4.0
    pos = [(0.0, 0.0, 0.0), (0.2, 0.0, 0.0)]
    pts = np.array([(x, 0.0, 0.0) for x in np.linspace(0.25, 0.45, 9)])
    crit = Criteria(irradiance_change=100.0)
    got = {}
    for clamp in (False, True):
        cache = cache_of(plane, clamp_extrapolation=clamp, criteria=crit)
        cache.insert(fields(pos, [0.6, 0.6], irradiance=[(1, 1, 1), (2, 2, 2)], gradient=grad))
        look = cache.lookup(surface(pts))
        assert (look.count == 2).all()
        got[clamp] = look.irradiance
    assert got[False][:, 0].max() > 2.3 and got[False][:, 2].min() < 0.9
    assert (got[True] >= 1.0 - 1e-6).all() and (got[True] <= 2.0 + 1e-6).all()
    rec = cache.records
    s = surface(pts)
    q, r = np.repeat(np.arange(len(pts)), 2), np.tile([0, 1], len(pts))
    w = spatial_weight_rate(crit, s.p[q], s.ns[q], rec.position[r], rec.normal[r], rec.radius[r],
                            rec.change_rate[r], rec.wall[r]).reshape(-1, 2)
    e = rec.irradiance[r] + np.einsum("kcx,kx->kc", rec.gradient[r], s.p[q] - rec.position[r])
    e = np.clip(e, 1.0, 2.0).reshape(-1, 2, 3)
    np.testing.assert_allclose(got[True], (w[..., None] * e).sum(1) / w.sum(1)[:, None], rtol=1e-5)


@pytest.mark.parametrize("clamp", [False, True])
def test_irradiance_sums_direct_and_from_pairs(plane, clamp):
    """The irradiance kernel's sums, made pair by pair as it meets them (flags off) or from its
    buffered pairs (clamp), are bit for bit the sums from its emitted pairs (the leak guard's path)."""
    rng = np.random.default_rng(4)
    n, m = 3000, 2000
    settings = ILVSettings(clamp_extrapolation=clamp, criteria=Criteria(irradiance_change=1e9))
    cache = cache_of(plane, clamp_extrapolation=clamp, criteria=settings.criteria)
    f = fields(np.c_[rng.uniform(-1, 1, (n, 2)), np.zeros(n)], rng.uniform(0.02, 0.1, n))
    f["irradiance"] = rng.uniform(0.5, 2.0, (n, 3)).astype(np.float32)
    f["caustic"] = rng.uniform(0.0, 1.0, (n, 3)).astype(np.float32)
    f["gradient"] = rng.normal(0.0, 2.0, (n, 3, 3)).astype(np.float32)
    cache.insert(f)
    s = surface(np.c_[rng.uniform(-1, 1, (m, 2)), np.zeros(m)])
    di = np.arange(m)
    rec, sp = cache.store.records, cache.store.spatial.snapshot()
    looks = [Lookup.empty(m), Lookup.empty(m)]
    floor = interpolation.query_floor(s)
    used = interpolation._lookup_irradiance(sp, rec, settings, s, di, looks[0], floor)
    pairs = interpolation._lookup_irradiance(sp, rec, settings, s, di, looks[1], floor, emit=True)
    used_pairs = interpolation._reduce_irradiance(rec, settings, s, di, pairs, looks[1])
    assert looks[0].count.mean() > 5
    for name in ("count", "weight", "irradiance", "caustic"):
        np.testing.assert_array_equal(getattr(looks[0], name), getattr(looks[1], name))
    np.testing.assert_array_equal(used, used_pairs)


# -- leak guard -----------------------------------------------------------------------------------
LIT = np.array([(x, y, 0.0) for x in (0.04, 0.1, 0.2) for y in np.linspace(-0.6, 0.6, 5)])
DARK = LIT * [-1, 1, 1]


def leaky_records(cache, ctx, rng):
    """Records gathered on both sides of the wall whose wall plane is the floor's and whose radius is
    0.45 m (as when their nearest gather hit was not the thin wall: a door jamb, a piece of furniture),
    so only the leak guard can keep the lit ones off the dark floor."""
    f = compute(ctx, cache.rt, ILVSettings(gather_m=16, gather_n=32), surface_below(ctx, np.r_[LIT, DARK]),
                rng, diagonal=cache.diagonal)
    f["wall"][:] = (0.0, 0.0, 1.0, 0.0)
    f["radius"][:] = 0.45
    f["d_avg"][:] = np.maximum(f["d_avg"], 0.45)
    return f


def within(points, centres, radius=0.45):
    """How many of ``centres`` lie within ``radius`` of each point."""
    return (np.linalg.norm(points[:, None] - centres[None], axis=2) < radius).sum(1)


def test_leak_guard_zeroes_records_behind_the_wall(rooms):
    """Floor points next to the wall: without the guard the other side's records count there too and
    the lit side's E leaks onto the dark floor; with it only each side's own records count, and the
    dark floor's E matches RT's exact 0."""
    out = {}
    for guard in (False, True):
        # no irradiance-change limit: which records count is then a matter of distance (``within``)
        cache = cache_of(rooms, leak_guard=guard, criteria=Criteria(irradiance_change=1e9))
        cache.insert(leaky_records(cache, rooms, np.random.default_rng(3)))
        level = cache.records.irradiance[:len(LIT)].mean()
        out[guard] = (cache.lookup(surface_below(rooms, DARK)), cache.lookup(surface_below(rooms, LIT)))
    assert level > 1.0
    (dark0, lit0), (dark1, lit1) = out[False], out[True]
    np.testing.assert_array_equal(dark0.count, within(DARK, LIT) + within(DARK, DARK))
    np.testing.assert_array_equal(lit0.count, within(LIT, LIT) + within(LIT, DARK))
    assert dark0.irradiance.mean() > 0.2 * level
    np.testing.assert_array_equal(dark1.count, within(DARK, DARK))
    np.testing.assert_array_equal(lit1.count, within(LIT, LIT))
    assert np.abs(dark1.irradiance).max() <= 0.02 * level
    assert (lit1.irradiance.mean(1) > lit0.irradiance.mean(1)).all()  # the dark records no longer dilute it


def test_leak_guard_in_the_glossy_lookup(rooms):
    """Glossy records on the lit floor: valid at glossy points on the dark floor without the guard, not with it."""
    counts = {}
    for guard in (False, True):
        cache = cache_of(rooms, leak_guard=guard)
        cache.insert(fields(LIT, np.full(len(LIT), 0.5), material=GLOSSY))
        counts[guard] = (cache.lookup(surface(DARK, GLOSSY)).glossy_count,
                         cache.lookup(surface(LIT, GLOSSY)).glossy_count)
    assert (counts[False][0] > 0).all() and (counts[True][0] == 0).all()
    np.testing.assert_array_equal(counts[True][1], counts[False][1])
    assert (counts[True][1] > 0).all()


def test_leak_guard_with_nothing_to_test():
    """A lookup whose points have no diffuse lobe (a rough metal) while no glossy record exists has no
    pair to trace: the guard has nothing to do (it raised "need at least one array to concatenate")."""
    sc = SceneModel()
    sc.materials.add("metal", base_color=(0.9, 0.9, 0.9), metallic=1.0, roughness=0.35)
    sc.add_mesh(quad((0, 0, 0), (2, 0, 0), (0, 2, 0)), 0)
    ctx = build(sc)
    cache = cache_of(ctx, leak_guard=True)
    look = cache.lookup(surface([(0.5, 0.5, 0.0), (1.0, 1.0, 0.0)], 0))
    assert (look.count == 0).all() and (look.glossy_count == 0).all() and (look.weight == 0).all()
    cache.insert(fields([(0.6, 0.5, 0.0)], [0.5], material=0))  # a glossy record now: one pair, traced
    assert (cache.lookup(surface([(0.5, 0.5, 0.0)], 0)).glossy_count == 1).all()


def test_leak_guard_keeps_records_over_a_convex_crease():
    """A roof of two planes meeting at a ridge (normals 20 degrees apart, within the curvature
    criterion): the straight segment between points on either side passes under the ridge, but a
    record's own surface does not hide it from the other side's points: the guard changes nothing."""
    half = np.radians(10.0)
    sc = SceneModel()
    sc.materials.add("diffuse", base_color=(0.6, 0.5, 0.4), specular=0.0)
    for side in (1, -1):
        down = 0.5 * np.array([side * np.cos(half), 0.0, -np.sin(half)])  # from the ridge (x = z = 0) down one side
        sc.add_mesh(quad(down, down, (0, 1, 0)), 0)
    ctx = build(sc)
    along = np.linspace(0.05, 0.3, 6)
    pts = np.array([(side * l * np.cos(half), y, -l * np.sin(half)) for side in (1, -1) for l in along
                    for y in (-0.2, 0.2)])
    normals = np.where(pts[:, :1] > 0, [np.sin(half), 0, np.cos(half)], [-np.sin(half), 0, np.cos(half)])
    right = pts[:, 0] > 0
    looks = []
    rng = np.random.default_rng(5)
    e = rng.uniform(0.5, 2.0, (right.sum(), 3)).astype(np.float32)
    grad = rng.normal(0.0, 0.5, (right.sum(), 3, 3)).astype(np.float32)
    for guard in (False, True):
        cache = cache_of(ctx, leak_guard=guard, criteria=Criteria(irradiance_change=1e9))
        f = fields(pts[right], np.full(right.sum(), 0.5))
        f["normal"] = normals[right].astype(np.float32)
        f["irradiance"], f["gradient"] = e, grad
        cache.insert(f)
        s = surface(pts[~right])
        s.ns[:] = s.ng[:] = normals[~right]
        looks.append(cache.lookup(s))
    assert (looks[0].count > 0).all()
    np.testing.assert_array_equal(looks[1].count, looks[0].count)
    # nothing hidden: the guard's sums (from the emitted pairs) are the plain lookup's
    assert np.ptp(looks[0].irradiance) > 0.1
    np.testing.assert_allclose(looks[1].irradiance, looks[0].irradiance, rtol=1e-12)
    np.testing.assert_allclose(looks[1].weight, looks[0].weight, rtol=1e-12)
    assert ctx.tracer.occluded(pts[:1] + [0, 0, 1e-4], (pts[-1] - pts[0])[None], [1.0])[0]  # the chord is hidden


def test_leak_guard_keeps_a_crevice_divider():
    """A shallow valley (two planes, normals 20 degrees apart, facing each other: concave) under a
    plate 7 cm above its floor, and a divider from the valley's bottom up to the plate: records on
    one side are hidden from points on the other. The lift of a convex pair (0.5 |AB| |n_A - n_B|)
    would raise both ends above the plate (the lift itself is not traced), and the ray would pass
    over the divider; a concave pair is lifted by the offset only, so the guard hides them."""
    half = np.radians(10.0)
    sc = SceneModel()
    sc.materials.add("diffuse", base_color=(0.6, 0.5, 0.4), specular=0.0)
    for side in (1, -1):
        up = 0.25 * np.array([side * np.cos(half), 0.0, np.sin(half)])  # from the bottom (x = z = 0) up one side
        sc.add_mesh(quad(up, up, (0, 0.5, 0)), 0)
    sc.add_mesh(quad((0, 0, 0.07), (0.6, 0, 0), (0, 0.5, 0)), 0)   # the plate
    sc.add_mesh(quad((0, 0, 0.035), (0, 0.5, 0), (0, 0, 0.035)), 0)  # the divider, bottom to plate
    ctx = build(sc)
    along = np.linspace(0.2, 0.3, 4)
    pts = np.array([(side * l * np.cos(half), y, l * np.sin(half)) for side in (1, -1) for l in along
                    for y in (-0.1, 0.1)])
    normals = np.where(pts[:, :1] > 0, [-np.sin(half), 0, np.cos(half)], [np.sin(half), 0, np.cos(half)])
    right = pts[:, 0] > 0
    counts = []
    for guard in (False, True):
        cache = cache_of(ctx, leak_guard=guard)
        f = fields(pts[right], np.full(right.sum(), 0.7))
        f["normal"] = normals[right].astype(np.float32)
        cache.insert(f)
        s = surface(pts[~right])
        s.ns[:] = s.ng[:] = normals[~right]
        counts.append(cache.lookup(s).count)
    assert (counts[0] > 0).all() and (counts[1] == 0).all()
    # the convex lift would have let the ray over the divider
    a, b = pts[~right][0], pts[right][0]
    lift = 0.5 * np.linalg.norm(b - a) * np.linalg.norm(normals[~right][0] - normals[right][0])
    assert lift * np.cos(half) + a[2] > 0.07
    a_o, b_o = a + normals[~right][0] * lift, b + normals[right][0] * lift
    assert not ctx.tracer.occluded(a_o[None], (b_o - a_o)[None], [1.0])[0]


def test_leak_guard_render(rooms):
    """An ILV render that starts from records on the lit side whose wall plane is the floor's
    (``leaky_records``): without the guard they light the dark room's floor near the wall, where
    RT's image is exactly 0; with it they are hidden there, the render computes the dark room's
    own records, and the dark room stays dark (the image is finite, the lit side lit)."""
    cam = Camera.look_at((0, -2.5, 2.0), (0, 0, 0.2), fov_deg=60, width=16, height=16)
    st = RenderSettings(pixel_samples=1, light_samples=1, threads=1, seed=1, tile_size=16, gather_m=8, gather_n=16)
    rt, _ = methods.render(rooms, cam, st, "rt")
    dark = rt.combined[..., :3].sum(-1) == 0
    out = {}
    for guard in (False, True):
        ilv = ILVSettings(gather_m=8, gather_n=16, leak_guard=guard, criteria=Criteria(irradiance_change=1e9))
        cache = ILVCache(rooms, st, ilv, key=ILVCache.key_for(rooms.scene, st, ilv))
        f = leaky_records(cache, rooms, np.random.default_rng(3))
        cache.insert({k: v[:len(LIT)] for k, v in f.items()})  # the lit side's records only
        res, _ = methods.render(rooms, cam, st, "ilv", cache=cache, ilv_settings=ilv)
        assert np.isfinite(res.combined).all()
        out[guard] = res.combined[..., :3].sum(-1)
    level = out[True][~dark].mean()
    assert dark.sum() > 20 and level > 0
    assert out[False][dark].max() > 0.05 * level  # the leak
    assert out[True][dark].max() <= 1e-3 * level


def test_leak_guard_render_smoke(rooms):
    """An ILV render with the guard on and large records (min_radius 20 % of the diagonal wins over
    the nearest hit) is finite, and its records leave the dark floor dark."""
    cam = Camera.look_at((0, -2.5, 2.0), (0, 0, 0.2), fov_deg=60, width=16, height=16)
    st = RenderSettings(pixel_samples=1, light_samples=1, threads=1, seed=1, tile_size=16, gather_m=8, gather_n=16)
    res, cache = methods.render(rooms, cam, st, "ilv", ilv_settings=ILVSettings(
        gather_m=8, gather_n=16, leak_guard=True, min_radius=0.2))
    assert np.isfinite(res.combined).all() and res.combined.mean() > 0
    look = cache.lookup(surface_below(rooms, DARK))
    assert np.abs(look.irradiance).max() <= 0.02 * cache.records.irradiance.max()


# -- the screen-space spacing off -----------------------------------------------------------------
def test_spacing_off_values(rooms):
    """min_radius_pixels = 0 and max_radius_pixels = 1e9 leave only the world bounds, with or without a
    camera (no 0 * inf), and an F12 with them is finite."""
    st = ILVSettings(min_radius_pixels=0.0, max_radius_pixels=1e9)
    cam = Camera.look_at((0, -2.5, 2.0), (0, 0, 0.2), fov_deg=60, width=16, height=16)
    d_avg = np.array([0.001, 0.5, 3.0, np.inf])
    d_min = np.full(4, np.inf)
    kappa = np.zeros(4)
    pts = np.zeros((4, 3))
    lo, hi = st.min_radius * 4.0, st.max_radius * 4.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for fp in (np.full(4, np.inf), pixel_footprint(cam, pts)):
            r, _ = validity_radius(st, d_avg, d_min, kappa, fp, 4.0)
            np.testing.assert_allclose(r, np.clip(d_avg, lo, hi))
    on = validity_radius(ILVSettings(), d_avg, d_min, kappa, pixel_footprint(cam, pts), 4.0)[0]
    assert not np.allclose(on, np.clip(d_avg, lo, hi))  # the default spacing does bound them
    rs = RenderSettings(pixel_samples=1, light_samples=1, threads=1, seed=1, tile_size=16, gather_m=8, gather_n=16)
    res, cache = methods.render(rooms, cam, rs, "ilv", ilv_settings=ILVSettings(
        gather_m=8, gather_n=16, min_radius_pixels=0.0, max_radius_pixels=1e9))
    assert np.isfinite(res.combined).all() and res.combined.mean() > 0 and len(cache) > 0


# -- records a wide beam enlarged: their reach -----------------------------------------------------
def test_a_record_made_through_a_wide_beam_reaches_points_seen_directly_as_the_direct_view_would(rooms):
    """A floor point 0.1 from the wall seen through glass by a beam 1 unit wide: the beam's bound
    (4 of its pixels) keeps the record as large as d_avg allows, past the nearest hit (the wall);
    its ``reach``, what a point seen directly may use, is the direct view's radius there, within
    the nearest hit. Seen directly, reach and radius are one."""
    from dataclasses import replace

    st = ILVSettings()
    rt = RenderSettings(threads=1)
    diag = 4.58
    p = np.array([[0.1, 0.0, 0.0]], np.float32)
    through = replace(surface(p), footprint=np.array([1.0], np.float32))
    f = compute(rooms, rt, st, through, np.random.default_rng(0), footprint=np.array([1.0]), diagonal=diag,
                direct=np.array([0.001]))
    assert f["reach"][0] < 0.1  # short of the wall
    assert f["radius"][0] > 2.5 * f["reach"][0]
    seen = compute(rooms, rt, st, surface(p), np.random.default_rng(0), footprint=np.array([0.001]), diagonal=diag)
    np.testing.assert_array_equal(seen["reach"], seen["radius"])
    assert seen["radius"][0] < 0.1


def test_a_point_seen_directly_counts_a_beam_enlarged_record_only_within_its_reach(plane):
    """Record radius 1, reach 0.2: at 0.5 a point seen directly (footprint NaN, or none given) does
    not count it; points seen through glass (narrow or wide beams) do. At 0.1 every point counts
    it. The glossy part follows the same rule."""
    from dataclasses import replace

    for mat in (DIFFUSE, GLOSSY):
        cache = cache_of(plane)
        f = fields([[0.0, 0.0, 0.0]], 1.0, material=mat)
        f["reach"] = np.array([0.2], np.float32)
        cache.insert(f)
        far = np.array([[0.5, 0.0, 0.0]] * 3, np.float32)
        s = replace(surface(far, mat), footprint=np.array([np.nan, 0.01, 0.25], np.float32))
        look = cache.lookup(s)
        count = look.count if mat == DIFFUSE else look.glossy_count
        np.testing.assert_array_equal(count, [0, 1, 1])
        near = replace(surface(np.array([[0.1, 0.0, 0.0]] * 3, np.float32), mat), footprint=s.footprint)
        look = cache.lookup(near)
        np.testing.assert_array_equal(look.count if mat == DIFFUSE else look.glossy_count, [1, 1, 1])
        plain = cache.lookup(surface(far, mat))  # no footprint at all: seen directly
        np.testing.assert_array_equal(plain.count if mat == DIFFUSE else plain.glossy_count, [0, 0, 0])
