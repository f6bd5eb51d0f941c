"""The caustic cache (ilv_engine/caustics, issue 15): photons from the lights through mirrors and
glass, their density estimate against closed forms, flux conservation, no double counting with the
paths, the progressive radius, and scenes with nothing to cache or with bad lights."""
from __future__ import annotations

import time

import numpy as np

from core_util import box, build, quad, smooth_sphere, surface_below
from ilv_engine.caustics import CausticCache
from ilv_engine.caustics import cache as caustic_cache
from ilv_engine.integrator import gather_cells, indirect_gather, shade_pixels
from ilv_engine.scene import POINT, SUN, Camera, SceneModel
from ilv_engine.settings import RenderSettings



def mirror_scene(P=100.0, r=1.0, h_light=1.2, h_mirror=2.3, half=3.0):
    """A diffuse floor (rho 0.5), a point light (a sphere of radius r) and a mirror above it facing
    down: the floor sees the light's mirror image (test_integrator's caustic scene, a smaller mirror
    so that the photons are aimed at less)."""
    sc = SceneModel()
    f = sc.materials.add("floor", base_color=(0.5,) * 3, specular=0.0)
    sc.add_mesh(quad((0, 0, 0), (20, 0, 0), (0, 20, 0)), f, name="Floor")
    m = sc.materials.add("mirror", base_color=(1, 1, 1), metallic=1.0, roughness=0.0)
    sc.add_mesh(quad((0, 0, h_mirror), (0, half, 0), (half, 0, 0)), m, name="Mirror")  # facing down
    sc.lights.add(POINT, position=(0, 0, h_light), power=(P,) * 3, radius=r, soft_falloff=False)
    return sc


def image_irradiance(P=100.0, r=1.0, h_light=1.2, h_mirror=2.3):
    """E at the floor's origin from the light's mirror image: pi L (r / d_img)^2 (a full small cone)."""
    L = P / (4 * np.pi * np.pi * r * r)
    d_img = 2 * h_mirror - h_light
    return np.pi * L * (r / d_img) ** 2, d_img


def estimate_with_error(cache, p, n):
    """The kernel estimate at one point written out in numpy, with its standard error from the
    photons' own terms (each photon an independent sample: var = sum of the squared terms)."""
    ph, r = cache.photons, float(cache.radius_at(p)[0])
    off = ph.position.astype(np.float64) - p
    d2 = (off ** 2).sum(axis=1)
    ok = ((d2 < r * r) & (ph.normal @ n >= caustic_cache.SAME_SURFACE_COS)
          & (np.abs(off @ n) <= caustic_cache.PLANE_TOLERANCE * r))
    w = 2.0 / (np.pi * r * r) * (1.0 - d2[ok] / (r * r))
    terms = w[:, None] * ph.power[ok].astype(np.float64)
    return terms.sum(axis=0), np.sqrt((terms ** 2).sum(axis=0)), int(ok.sum())


def test_the_mirror_image_of_a_light_lands_as_its_closed_form():
    ctx = build(mirror_scene())
    st = RenderSettings(caustic_photons=1 << 18)
    cache = ctx.caustics_for(st)
    assert isinstance(cache, CausticCache) and cache.passes == 1 and len(cache.photons) > 50_000
    for _ in range(7):  # progressive passes: 2M photons
        cache.refine(1 << 18)
    p, n = np.zeros(3), np.array([0.0, 0.0, 1.0])
    e_np, se, count = estimate_with_error(cache, p, n)
    e, d = cache.estimate(p[None].astype(np.float32), n[None].astype(np.float32))
    np.testing.assert_allclose(e[0], e_np, rtol=1e-4)  # the kernel is the formula
    np.testing.assert_allclose(d[0], [0, 0, 1], atol=0.02)  # the light vector: from the zenith
    expected, d_img = image_irradiance()
    bias = 0.5 * cache.radius ** 2 / d_img ** 2  # E ~ (1 + rho^2 / d^2)^-1.5 averaged over the kernel
    assert cache.radius_at(p)[0] <= cache.radius
    assert count > 400 and se[0] < 0.05 * expected  # an informative test
    assert abs(e[0, 0] - expected) <= 4 * se[0] + bias * expected, (e[0], expected, se, cache.radius)


def test_with_the_cache_the_paths_leave_the_caustic_to_it():
    """No light is counted twice: with the cache, a gather that reaches the light through the mirror
    counts nothing of it; shade_pixels' Caustics pass is the cache's kd / pi E_c."""
    ctx = build(mirror_scene())
    st = RenderSettings(gather_m=64, gather_n=32, diffuse_bounces=1, caustic_photons=1 << 18)
    s = surface_below(ctx, [(0.0, 0.0, 0.0)])
    rng = np.random.default_rng(0)
    u1, u2 = gather_cells(st, np.zeros(1, np.int64), 1, rng)
    ind, caus = indirect_gather(ctx, st, s, u1, u2, rng, None)
    assert not caus.any()
    _, off = indirect_gather(ctx, st.with_(caustic_photons=0), s, u1, u2, np.random.default_rng(0), None)
    assert off.any()  # without the cache, the same gather counts the light through the mirror
    cam = Camera.look_at((1.0, 0, 0.5), (0, 0, 0), fov_deg=0.5, width=1, height=1)
    out = shade_pixels(ctx, st.with_(pixel_samples=1, light_samples=1), cam, np.array([0]), np.array([0]),
                       np.random.default_rng(2))
    cache = ctx.caustics_for(st)
    e, _ = cache.estimate(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32))
    np.testing.assert_allclose(out["caustics"][0], 0.5 / np.pi * e[0], rtol=0.02)


def glass_ball_room(light_inside=False, P=50.0):
    """A closed diffuse room (a box seen from inside) with a smooth glass ball and a point light."""
    sc = SceneModel()
    wall = sc.materials.add("wall", base_color=(0.5, 0.5, 0.5))
    room = box((-3, -3, 0), (3, 3, 4))
    sc.add_mesh(room[:, ::-1], wall, name="Room")  # reversed corners: normals face inwards
    glass = sc.materials.add("glass", base_color=(1, 1, 1), transmission=1.0, ior=1.5, roughness=0.0)
    tris, nrm = smooth_sphere((0, 0, 1.5), 0.6, rings=24, segments=48)
    sc.add_mesh(tris, glass, normals=nrm, name="Ball")
    pos = (0, 0, 1.5) if light_inside else (0.4, -0.2, 3.5)
    sc.lights.add(POINT, position=pos, power=(P,) * 3, radius=0.0)
    return sc, pos


def test_the_flux_through_the_glass_is_conserved():
    """Every photon aimed at the ball's bounding sphere ends on a wall of the closed room (clear
    glass absorbs nothing; only the transmission bounce limit can end a chain): their power sums to
    the light's intensity times the cone's solid angle, P / (4 pi) Omega."""
    sc, pos = glass_ball_room()
    ctx = build(sc)
    cache = CausticCache(ctx, RenderSettings(transmission_bounces=64, glossy_bounces=64, max_bounces=128))
    cache.refine(200_000)
    t = cache.target
    dist = np.linalg.norm(t.center - np.asarray(pos))
    omega = 2 * np.pi * (1 - np.sqrt(1 - (t.radius / dist) ** 2))
    hit_ball = 1.0  # the cone is the ball's bounding sphere: a few rays near its rim miss the ball
    total = cache.photons.power.sum(axis=0).astype(np.float64)
    np.testing.assert_allclose(total, 50.0 / (4 * np.pi) * omega * hit_ball, rtol=0.02)
    assert np.isfinite(cache.photons.power).all() and (cache.photons.power > 0).all()
    # the focus under the ball is far brighter than the floor's average caustic
    e, _ = cache.estimate(np.array([[0.0, 0.0, 0.0]], np.float32), np.array([[0, 0, 1]], np.float32))
    floor = cache.photons.position[:, 2] < 1e-3
    assert e[0, 0] > 3 * cache.photons.power[floor, 0].sum() / 36.0


def test_passes_shrink_the_radius_and_keep_the_estimate():
    ctx = build(mirror_scene())
    cache = CausticCache(ctx, RenderSettings())
    cache.refine(1 << 17)
    r1 = cache.radius
    p, n = np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32)
    e1 = cache.estimate(p, n)[0][0, 0]
    for _ in range(3):
        cache.refine(1 << 17)
    assert cache.passes == 4
    np.testing.assert_allclose(cache.radius, r1 * 4 ** (0.5 * (caustic_cache.ALPHA - 1)), rtol=1e-6)
    e4, se, _ = estimate_with_error(cache, p[0].astype(np.float64), n[0].astype(np.float64))
    expected, _ = image_irradiance()
    assert abs(e4[0] - expected) < 4 * se[0] + 0.02 * expected
    assert abs(e1 - expected) < 0.25 * expected
    # passes average: the stored flux stays that of one pass
    one = CausticCache(ctx, RenderSettings())
    one.refine(1 << 17)
    np.testing.assert_allclose(cache.photons.power.sum(axis=0), one.photons.power.sum(axis=0), rtol=0.02)


def test_nothing_is_built_for_what_a_scene_lacks():
    sc = SceneModel()
    f = sc.materials.add("floor", base_color=(0.5,) * 3)
    sc.add_mesh(quad((0, 0, 0), (2, 0, 0), (0, 2, 0)), f)
    sc.lights.add(POINT, position=(0, 0, 1), power=(10,) * 3)
    ctx = build(sc)
    assert ctx.caustics_for(RenderSettings()) is None  # no mirror, no glass
    ctx = build(mirror_scene())
    assert ctx.caustics_for(RenderSettings(caustic_photons=0)) is None  # off
    on = ctx.caustics_for(RenderSettings(caustic_photons=1 << 14))
    assert on is not None and on.shot == 1 << 14
    assert ctx.caustics_for(RenderSettings(caustic_photons=1 << 14)) is on  # kept
    assert ctx.caustics_for(RenderSettings(caustic_photons=1 << 15)).shot == 1 << 15  # a setting changed: rebuilt
    dark = build(mirror_scene(P=0.0))
    assert dark.caustics_for(RenderSettings()) is None  # a light of zero power shoots nothing


def test_bad_lights_and_mirrors_take_bounded_time_and_stay_finite():
    """A light inside a closed glass ball (photons over the whole sphere of directions, out through
    the glass), total internal reflection, a mirror facing a mirror: bounded by the bounce limits."""
    sc, _ = glass_ball_room(light_inside=True)
    ctx = build(sc)
    t0 = time.perf_counter()
    cache = CausticCache(ctx, RenderSettings())
    cache.refine(50_000)
    assert len(cache.photons) > 10_000 and np.isfinite(cache.photons.power).all()
    sc = SceneModel()
    m = sc.materials.add("mirror", base_color=(1, 1, 1), metallic=1.0, roughness=0.0)
    f = sc.materials.add("floor", base_color=(0.5,) * 3)
    sc.add_mesh(quad((0, 0, 0), (0, 5, 0), (5, 0, 0)), m)       # facing down
    sc.add_mesh(quad((0, 0, -1), (5, 0, 0), (0, 5, 0)), m)      # facing up, 1 below
    sc.add_mesh(quad((0, 0, -0.5), (0.2, 0, 0), (0, 0.2, 0)), f)  # a small card between them
    sc.lights.add(POINT, position=(1, 1, -0.5), power=(10,) * 3)
    ctx = build(sc)
    cache = CausticCache(ctx, RenderSettings(glossy_bounces=4))
    cache.refine(50_000)
    assert np.isfinite(cache.photons.power).all()
    assert time.perf_counter() - t0 < 60


def test_a_floor_inside_glass_gets_the_caustic_the_paths_give():
    """An open glass box (no bottom) on a floor, a sphere light above: the floor under it lies inside
    the glass. Photons and the camera paths' gather (the cache off) agree there: photons scale by
    1 / eta^2 entering the glass, the adjoint of the paths' unscaled radiance (Cycles'). Without the
    factor the photons gave 2.25 times the gathers (Cornell Box 2's floor under its block).
    The gather's 256 x 512 cells see the light in about 3 % of them: a standard error near 1.2 %."""
    sc = SceneModel()
    f = sc.materials.add("floor", base_color=(0.5,) * 3, specular=0.0)
    sc.add_mesh(quad((0, 0, 0), (10, 0, 0), (0, 10, 0)), f)
    glass = sc.materials.add("glass", base_color=(1, 1, 1), transmission=1.0, ior=1.5, roughness=0.0)
    walls = box((-1, -1, 0), (1, 1, 1.5))
    bottom = np.all(np.abs(walls[:, :, 2]) < 1e-9, axis=1)
    sc.add_mesh(walls[~bottom], glass)
    sc.lights.add(POINT, position=(0, 0, 3), power=(100,) * 3, radius=0.5, soft_falloff=False)
    ctx = build(sc)
    st = RenderSettings(caustic_photons=1 << 19, gather_m=256, gather_n=512, diffuse_bounces=1)
    cache = ctx.caustics_for(st)
    for _ in range(3):
        cache.refine(1 << 19)
    s = surface_below(ctx, [(0.0, 0.0, 0.0)], height=0.001)
    e, se, count = estimate_with_error(cache, np.zeros(3), np.array([0.0, 0.0, 1.0]))
    rng = np.random.default_rng(0)
    u1, u2 = gather_cells(st, np.zeros(1, np.int64), 1, rng)
    _, caus = indirect_gather(ctx, st.with_(caustic_photons=0), s, u1, u2, rng, None)
    path = caus[0, 0] / 0.5 * np.pi  # kd / pi E
    assert count > 150
    assert abs(e[0] - path) < 4 * np.hypot(se[0], 0.012 * path), (e[0], se[0], path)
    assert abs(e[0] * 2.25 - path) > 0.5 * path  # the factor matters


def test_the_later_vertices_table_sees_a_floor_on_which_the_photons_lie():
    """The floor is the lowest surface photons land on: its plane was the table's cell boundary, so
    rounding split its photons and its points between two layers, and 43 % of the lookups found no
    photon (the table's mean E was 0.57 of the full estimate's). With the plane mid-cell the table
    agrees with the estimate on average (cells of 2 radii: within 5 %) and misses no point."""
    ctx = build(mirror_scene())
    cache = ctx.caustics_for(RenderSettings())
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-1, 1, (2000, 2)), np.zeros(2000)].astype(np.float32)
    s = surface_below(ctx, pts, height=0.01)
    s.p[:, 2] += rng.uniform(-2e-6, 2e-6, len(pts)).astype(np.float32)  # hits scatter about the plane
    e, _ = cache.estimate(s.p, s.ng)
    table = cache.secondary(s)[:, 0] / (0.5 / np.pi)
    assert (table > 0).all()
    np.testing.assert_allclose(table.mean(), e[:, 0].mean(), rtol=0.05)


def test_a_sun_outside_a_closed_room_sends_no_photons_through_its_walls():
    """Sun photons start beyond the whole scene: in a closed room the walls block them, as they block
    the sun (they had started 4 target radii from the ball, inside the room, and lit its glass)."""
    sc, _ = glass_ball_room()
    sc.lights = type(sc.lights)()
    sc.lights.add(SUN, direction=(np.sqrt(0.5), 0.0, -np.sqrt(0.5)), power=(5.0,) * 3, angle=0.0)
    ctx = build(sc)
    cache = CausticCache(ctx, RenderSettings())
    cache.refine(1 << 14)
    assert len(cache.photons) == 0
    # without the room (its floor kept) the same sun's photons land through the ball
    opened = SceneModel()
    f = opened.materials.add("floor", base_color=(0.5,) * 3, specular=0.0)
    opened.add_mesh(quad((0, 0, 0), (30, 0, 0), (0, 30, 0)), f, name="Floor")
    glass = opened.materials.add("glass", base_color=(1, 1, 1), transmission=1.0, ior=1.5, roughness=0.0)
    tris, nrm = smooth_sphere((0, 0, 1.5), 0.6, rings=24, segments=48)
    opened.add_mesh(tris, glass, normals=nrm, name="Ball")
    opened.lights.add(SUN, direction=(np.sqrt(0.5), 0.0, -np.sqrt(0.5)), power=(5.0,) * 3, angle=0.0)
    lit = CausticCache(build(opened), RenderSettings())
    lit.refine(1 << 14)
    assert len(lit.photons) > 1000
