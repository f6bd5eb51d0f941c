"""The compiled forms of the per-frame passes (``ilv_engine.jit``) against their numpy forms.

The points come from a real session orbiting a room with a block (disocclusions, edges,
thin geometry), so every rule of the z-buffer and the depth culling is exercised.
"""
import copy
import os
import subprocess
import sys

import numpy as np
import pytest

from ilv_engine import jit
from ilv_engine.render_cache.dither import error_diffusion
from ilv_engine.render_cache.reproject import fill_holes, reproject
from ilv_engine.scene import Camera
from ilv_engine.session import ViewportSession, orbit_cameras
from test_session import ILV, SETTINGS, room

FIELDS = ("color", "depth", "point", "age", "weight", "count")


@pytest.fixture(scope="module")
def orbit():
    assert jit.available(), jit.status()  # numba is in requirements-dev.txt
    sc = room()
    c = Camera.look_at((0.0, -0.95, 1.0), (0.0, 1.0, 0.7), fov_deg=70, width=64, height=48)
    cams = orbit_cameras(c, sc, 12, 40.0)
    with jit.use(False):
        s = ViewportSession(sc, SETTINGS, "ilv", copy.deepcopy(ILV), fraction=0.1, seed=2)
        for cam in cams[:8]:
            s.step(cam)
    return s, cams


def both(fn):
    with jit.use(False):
        a = fn()
    with jit.use(True):
        b = fn()
    return a, b


@pytest.mark.parametrize("case", ["next view", "current view", "no view id", "edit region", "orthographic"])
def test_reprojection_is_the_same_in_both_forms(orbit, case):
    s, cams = orbit
    cam, view, suspect = cams[9], 10_000, None
    if case == "current view":
        cam, view = cams[7], s.view_id
    elif case == "no view id":
        view = None
    elif case == "edit region":
        region = np.zeros((cam.height, cam.width), bool)
        region[10:30, 20:50] = True
        suspect = (region, s.view_id - 2)
    elif case == "orthographic":
        cam = Camera.look_at((0.3, -0.9, 1.1), (0.0, 1.0, 0.7), width=64, height=48, ortho_scale=2.5)
    asked = []

    def occluded(camera, positions, normals):
        asked.append(len(positions))
        return s._occluded(camera, positions, normals)

    a, b = both(lambda: reproject(s.points, cam, view=view, occluded=occluded, suspect=suspect))
    assert (a.point >= 0).sum() > 0.3 * a.point.size
    for k in FIELDS:
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    assert asked[0] == asked[1] and asked[0] > 0  # the same pixels were sent to the ray test


@pytest.mark.parametrize("drop", [0.0, 0.6, 0.995])
def test_hole_filling_is_the_same_in_both_forms(orbit, drop):
    s, cams = orbit
    frame = reproject(s.points, cams[10], view=10_000)
    frame.point[np.random.default_rng(4).random(frame.point.shape) < drop] = -1
    a, b = both(lambda: fill_holes(copy.deepcopy(frame)).color)
    assert np.isfinite(b).all()
    np.testing.assert_allclose(a, b, rtol=2e-3, atol=1e-6)  # float32 sums in another order
    has = frame.point >= 0
    np.testing.assert_array_equal(a[has], frame.color[has])
    np.testing.assert_array_equal(b[has], frame.color[has])


@pytest.mark.parametrize("shape, density", [((48, 64), 0.08), ((7, 300), 0.5), ((200, 3), 0.95)])
def test_error_diffusion_is_the_same_in_both_forms(shape, density, rng):
    v = np.clip(rng.random(shape) * 2 * density, 0, 1)
    a, b = both(lambda: error_diffusion(v))
    np.testing.assert_array_equal(a, b)


def test_a_session_gives_the_same_frames_in_both_forms():
    sc = room()
    c = Camera.look_at((0.0, -0.95, 1.0), (0.0, 1.0, 0.7), fov_deg=70, width=40, height=30)
    cams = orbit_cameras(c, sc, 5, 20.0)

    def run():
        s = ViewportSession(sc, SETTINGS, "rc", fraction=0.1, seed=5)
        return [s.step(cam).image for cam in cams]

    a, b = both(run)
    for x, y in zip(a, b):
        np.testing.assert_allclose(x, y, rtol=1e-3, atol=1e-5)


def test_ilv_no_jit_selects_the_numpy_forms_and_says_so():
    code = "from ilv_engine import jit; print(jit.enabled(), jit.status())"
    env = dict(os.environ, ILV_NO_JIT="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                         cwd=os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    assert out.stdout.strip() == "False compiled kernels: off, disabled by ILV_NO_JIT"


@pytest.mark.parametrize("density", [0.3, 1.0, 3.0])
def test_reprojection_rules_on_random_points(density, rng):
    """Random points with few distinct depths, ages and views (ties everywhere), sparse and dense,
    random normals (facing tests, disagreeing neighbourhoods), some mixed."""
    from ilv_engine.render_cache.points import PointCache

    cam = Camera.look_at((0.0, -3.0, 0.0), (0.0, 0.0, 0.0), width=40, height=30)
    n = int(density * 40 * 30)
    pc = PointCache(n + 50)
    xz = rng.uniform(-1.2, 1.2, (n, 2))
    y = rng.integers(0, 4, n) * 0.5 - 0.5  # four depths: ties
    pos = np.stack([xz[:, 0], y, xz[:, 1]], 1).astype(np.float32)
    nrm = rng.normal(size=(n, 3)).astype(np.float32)
    nrm[:, 1] = -np.abs(nrm[:, 1]) * (rng.random(n) < 0.8) + np.abs(nrm[:, 1]) * (rng.random(n) < 0.1)
    slots = pc.add(pos, rng.random((n, 3)).astype(np.float32), weight=rng.random(n).astype(np.float32),
                   normal=nrm)
    pc.age[slots] = rng.integers(0, 4, n)
    pc.view[slots] = rng.integers(5, 8, n)
    pc.mixed[slots] = rng.random(n) < 0.1
    pc.alive[slots[::17]] = False
    region = rng.random((30, 40)) < 0.3
    hide = rng.random(1 << 16) < 0.5

    def occluded(camera, positions, normals):  # a fixed pseudo-random answer per position
        key = (np.abs(positions[:, 0] * 1e4).astype(np.int64) ^ np.abs(positions[:, 2] * 1e4).astype(np.int64))
        return hide[key & 0xFFFF]

    for view in (6, None):
        for suspect in (None, (region, 7)):
            a, b = both(lambda: reproject(pc, cam, view=view, occluded=occluded, suspect=suspect,
                                          depth_tolerance=0.05))
            for k in FIELDS:
                np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=f"{k} view={view}")


@pytest.mark.parametrize("kind, soft, radius, glossy", [
    ("POINT", False, 0.4, False),   # a sphere light (Cornell Box 1's)
    ("POINT", True, 0.05, True),    # a disk with soft falloff, GGX lobes
    ("POINT", False, 0.0, True),    # a true point
    ("SPOT", True, 0.1, True),
    ("SPOT", False, 0.0, False),
])
def test_next_event_estimation_is_the_same_in_both_forms(kind, soft, radius, glossy):
    from ilv_engine.camera import generate_rays
    from ilv_engine.integrator import RenderContext, direct_light, surface_at
    from ilv_engine.scene import LIGHT_KIND_NAMES

    sc = room()
    L = sc.lights
    L.kind[0], L.soft_falloff[0], L.radius[0] = LIGHT_KIND_NAMES[kind], soft, radius
    if kind == "SPOT":
        L.direction[0] = np.array([0.2, 0.1, -1.0]) / np.linalg.norm([0.2, 0.1, -1.0])
        L.spot_size[0], L.spot_blend[0] = 1.2, 0.3
    if glossy:
        sc.materials.specular[:], sc.materials.roughness[:] = 0.5, 0.3
    ctx = RenderContext.build(sc)
    cam = Camera.look_at((0.0, -0.95, 1.0), (0.0, 1.0, 0.7), fov_deg=70, width=48, height=36)
    yy, xx = np.mgrid[0:36, 0:48]
    o, d = generate_rays(cam, xx.ravel() + 0.5, yy.ravel() + 0.5)
    s = surface_at(ctx, o, d, ctx.tracer.intersect(o, d))
    for k in (1, 16):
        a, b = both(lambda: direct_light(ctx, s, np.random.default_rng(1), k))
        assert a.max() > 0 and (a == 0).any() if kind == "SPOT" else a.min() >= 0
        # the same random numbers, float32 in another order: equal to a few ulps of the brightest
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5 * a.max())


def test_record_search_is_the_same_in_both_forms(orbit, rng):
    """The ILV cache's spatial index (irradiance records, and glossy ones by icosahedron face)."""
    s, _ = orbit
    cache = s.cache
    assert len(cache.records) > 20
    pts = cache.records.position[rng.integers(0, len(cache.records), 3000)] + rng.normal(0, 0.05, (3000, 3))
    snap = cache.spatial.snapshot()
    (qa, ra), (qb, rb) = both(lambda: snap.contains(pts))
    assert len(qa) > 3000
    np.testing.assert_array_equal(qa, qb)
    np.testing.assert_array_equal(ra, rb)
    faces = rng.integers(0, 80, 3000)
    (qa, ra), (qb, rb) = both(lambda: cache.spatial.snapshot().contains(pts, faces))
    np.testing.assert_array_equal(qa, qb)
    np.testing.assert_array_equal(ra, rb)


def test_irradiance_lookup_is_the_same_in_both_forms(orbit, rng):
    """The ILV cache's diffuse lookup: containment, weights w_B and the weighted sums in one pass."""
    from ilv_engine.integrator import Surface

    s, _ = orbit
    cache = s.cache
    rec = cache.records
    pick = rng.integers(0, len(rec), 4000)
    p = (rec.position[pick] + rng.normal(0, 0.03, (4000, 3))).astype(np.float32)
    n = rec.normal[pick] + rng.normal(0, 0.2, (4000, 3)).astype(np.float32)
    n = (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(np.float32)
    surface = Surface(p, n, n, n, n, rec.material[pick], n, None)

    def run():
        before = rec.uses.copy()
        look = cache.lookup(surface)
        return look, rec.uses - before

    (a, ua), (b, ub) = both(run)
    assert (a.count > 0).mean() > 0.5 and (a.count == 0).any()  # most points find records, some none
    np.testing.assert_array_equal(a.count, b.count)
    np.testing.assert_array_equal(ua, ub)
    for name in ("irradiance", "caustic", "weight"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-5, atol=1e-9)


@pytest.mark.parametrize("width, kind", [(1.5, "BLACKMAN_HARRIS"), (2.5, "GAUSSIAN"), (3.0, "BOX")])
@pytest.mark.parametrize("shape", [(1, 1), (2, 7), (37, 53)])
def test_display_filter_is_the_same_in_both_forms(width, kind, shape, rng):
    from ilv_engine.render_cache.reconstruction import pixel_filter

    img = (rng.random(shape + (3,)) ** 4 * 50).astype(np.float32)
    a, b = both(lambda: pixel_filter(img, width, kind))
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("still", [False, True])
@pytest.mark.parametrize("use_weight", [False, True])
def test_priority_image_is_the_same_in_both_forms(orbit, still, use_weight, rng):
    from ilv_engine.render_cache.priority import priority_image

    s, cams = orbit
    frame = reproject(s.points, cams[8], view=s.view_id + 1)
    frame.point[rng.random(frame.point.shape) < 0.2] = -1  # scattered holes as well as the disoccluded ones
    frame.age[frame.point < 0] = 255
    frame.weight[frame.point < 0] = 0
    frame.weight[rng.random(frame.point.shape) < 0.05] = 0  # W = 0 points
    assert frame.empty.mean() > 0.2 and (frame.age < 255).any()
    a, b = both(lambda: priority_image(frame, use_weight=use_weight, still=still))
    np.testing.assert_array_equal(a, b)
    for shape in ((1, 1), (1, 5), (4, 1)):
        small = reproject(s.points, Camera(cams[8].view_matrix, cams[8].projection_matrix, shape[1], shape[0], False))
        a, b = both(lambda: priority_image(small, use_weight=use_weight, still=still))
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("dead_share", [0.0, 0.01, 0.5])
def test_point_cache_slots_and_aging_are_the_same_in_both_forms(dead_share, rng):
    from ilv_engine.render_cache.points import PointCache

    def run():
        cache = PointCache(5000)
        cache.add(np.zeros((5000, 3), np.float32), np.zeros((5000, 3), np.float32))
        cache.age[:] = np.random.default_rng(3).integers(0, 40, 5000)  # many equal ages
        cache.alive[np.random.default_rng(4).random(5000) < dead_share] = False
        slots = [cache.add(np.ones((k, 3), np.float32), np.ones((k, 3), np.float32)) for k in (10, 700, 3000)]
        cache.grow_older(amount=250)  # the points left from before the adds, ages 5 and up, reach MAX_AGE
        cache.grow_older()
        return slots, cache.age.copy(), cache.alive.copy()

    (sa, aa, la), (sb, ab, lb) = both(run)
    for x, y in zip(sa, sb):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(aa, ab)
    np.testing.assert_array_equal(la, lb)
    assert 0 < la.sum() < 5000  # some aged out


def test_point_cache_stores_are_the_same_in_both_forms(rng):
    """The viewport's add (W, normal, view id) over live, dead, refined and mixed slots."""
    from ilv_engine.render_cache.points import PointCache

    data = [(rng.random((k, 3), dtype=np.float32), rng.random((k, 3), dtype=np.float32),
             rng.random(k, dtype=np.float32), rng.standard_normal((k, 3)).astype(np.float32)) for k in (300, 900)]

    def run():
        cache = PointCache(1000)
        cache.add(np.zeros((1000, 3), np.float32), np.zeros((1000, 3), np.float32), obj=np.arange(1000))
        cache.age[:] = np.random.default_rng(3).integers(0, 40, 1000)
        cache.alive[::7] = False
        cache.mixed[::5] = True
        cache.samples[::3] = 9
        slots = [cache.add(p, r, w, view=v, normal=n) for v, (p, r, w, n) in enumerate(data, start=4)]
        fields = ("position", "radiance", "age", "weight", "object", "normal", "samples", "view", "mixed", "alive")
        return slots, [getattr(cache, f).copy() for f in fields]

    (sa, fa), (sb, fb) = both(run)
    for x, y in zip(sa + fa, sb + fb):
        np.testing.assert_array_equal(x, y)
    assert (fa[1] == 0).any() and (fa[7] == 5).any() and (fa[4] == -1).any() and fa[8].any()


def _glossy_room():
    """The test room with a glossy block and a spot light beside the point light."""
    from ilv_engine.scene import SPOT, SceneModel
    from test_session import box

    sc = SceneModel()
    w = sc.materials.add("wall", base_color=(0.7, 0.7, 0.7), specular=0.0)
    g = sc.materials.add("glossy", base_color=(0.3, 0.5, 0.8), roughness=0.25, specular=0.8)
    sc.add_mesh(box((-1, -1, 0), (1, 1, 2)), w, name="Room")
    sc.add_mesh(box((-0.4, -0.2, 0), (0.1, 0.3, 0.7)), g, name="Block")
    from ilv_engine.scene import POINT
    sc.lights.add(POINT, position=(0.3, -0.2, 1.7), power=(60.0,) * 3, radius=0.05)
    sc.lights.add(SPOT, position=(-0.5, 0.5, 1.8), direction=(0.2, -0.3, -1.0), power=(40.0,) * 3, radius=0.1)
    return sc


def test_surfaces_and_path_continuation_are_the_same_in_both_forms(rng):
    from ilv_engine.camera import generate_rays
    from ilv_engine.integrator import RenderContext, continue_paths, surface_at
    from ilv_engine.sampling import cosine_hemisphere, to_world
    from ilv_engine.settings import RenderSettings
    from ilv_engine.tracer import offset_origin

    ctx = RenderContext.build(_glossy_room())
    assert ctx.plain_paths and ctx.materials.spec_on.any()
    c = Camera.look_at((0.0, -0.95, 1.0), (0.0, 1.0, 0.7), fov_deg=70, width=64, height=48)
    n = 6000
    o, d = generate_rays(c, rng.random(n) * 64, rng.random(n) * 48)
    hits = ctx.tracer.intersect(o, d)
    a, b = both(lambda: surface_at(ctx, o, d, hits))
    for name in ("p", "ng", "ns", "ng_raw", "ns_raw", "mat", "wo", "prim"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    # gather rays from those points through several bounces (Russian roulette from the third)
    wi = to_world(cosine_hemisphere(rng.random(len(a.p)), rng.random(len(a.p))).astype(np.float32), a.ns)
    wi = wi.astype(np.float32)
    org = offset_origin(a.p, a.ng, wi)
    st = RenderSettings(diffuse_bounces=4)

    def run():
        first = np.empty(len(org), np.float32)
        ind, caus = continue_paths(ctx, st, org, wi, np.random.default_rng(9), None, first_hit=first)
        return ind, caus, first

    (ia, ca, fa), (ib, cb, fb) = both(run)
    np.testing.assert_array_equal(fa, fb)
    assert not ca.any() and not cb.any()  # no delta material: no caustic paths
    assert ia.mean() > 0
    # the same random numbers in the same order: each path's radiance agrees to float rounding
    close = np.all(np.abs(ia - ib) <= 1e-4 * (np.abs(ia) + 1e-3), axis=1)
    assert close.mean() > 0.999
    np.testing.assert_allclose(ia.mean(axis=0), ib.mean(axis=0), rtol=1e-4)


def test_scenes_with_delta_materials_keep_the_numpy_path_continuation():
    from ilv_engine.integrator import RenderContext

    sc = _glossy_room()
    sc.materials.add("glass", transmission=1.0, roughness=0.0)
    assert not RenderContext.build(sc).plain_paths
