"""The RT integrator against closed-form answers (furnaces, glass, mirrors, caustics, bookkeeping), and its
compiled passes against their numpy oracles."""
import numpy as np
import pytest

from core_util import box, build, quad, surface_below
from ilv_engine.camera import generate_rays
from ilv_engine.integrator import (COMPONENTS, PASSES, Cancelled, continue_paths, direct_light, gather_cells,
                                   indirect_gather, render_image, shade_pixels, surface_at)
from oracles import integrator as oracle
from ilv_engine.scene import POINT, Camera, SceneModel
from ilv_engine.settings import RenderSettings

ALL_PASSES = ["emission", "environment", "direct", "indirect", "caustics", "specular", "transmission"]


def furnace_scene(rho=0.5, le=1.0):
    sc = SceneModel()
    m = sc.materials.add("wall", base_color=(rho,) * 3, emission=(le,) * 3, specular=0.0)
    sc.add_mesh(box((-1, -1, -1), (1, 1, 1)), m, name="Cube")
    return sc


@pytest.fixture(scope="module")
def furnace():
    return build(furnace_scene())


@pytest.mark.parametrize("bounces,expected", [(0, 1.5), (1, 1.75), (4, 1.96875)])
def test_furnace_closed_cube(furnace, bounces, expected):
    """Le = 1 and albedo 0.5 everywhere: L = Le * sum_{k=0}^{D+1} rho^k.

    k = 0 is the emission seen by the camera, k = 1 the direct light at the first shading point,
    k = 2 .. D+1 next-event estimation at the D non-delta vertices of the gather paths.
    2 x 2 pixels with 16 samples x 1024 light samples and 16 x 1024 gather paths each: measured over
    seeds the per-pixel relative standard deviation is 0.1 % (direct) and 0.7 % (combined), so
    3 % per pixel (combined) and 1 % (direct) leave 4 to 10 standard deviations.
    """
    assert sum(0.5 ** k for k in range(bounces + 2)) == expected
    cam = Camera.look_at((-0.5, 0, 0), (1, 0, 0), fov_deg=30, width=2, height=2)
    st = RenderSettings(pixel_samples=16, gather_m=128, gather_n=128, light_samples=1024, diffuse_bounces=bounces,
                        seed=3, tile_size=8, threads=1)
    res = render_image(furnace, cam, st)
    comb = res.combined
    assert comb.shape == (2, 2, 3)
    np.testing.assert_allclose(comb, expected, rtol=0.03)
    np.testing.assert_allclose(comb.mean(), expected, rtol=0.01)
    np.testing.assert_allclose(res.passes["emission"], 1.0, rtol=1e-5)
    np.testing.assert_allclose(res.passes["direct"], 0.5, rtol=0.01)
    if bounces == 0:
        np.testing.assert_array_equal(res.passes["indirect"], 0.0)
    else:
        np.testing.assert_allclose(res.passes["indirect"], expected - 1.5, rtol=0.03 * expected / (expected - 1.5))
    for c in ("environment", "caustics", "specular", "transmission"):
        np.testing.assert_array_equal(res.passes[c], 0.0)


@pytest.mark.parametrize("rho,world", [(0.5, (1.0, 1.0, 1.0)), (0.8, (0.3, 0.6, 1.2))])
def test_environment_furnace(rho, world):
    """An upward diffuse plane under a uniform sky W: L = rho * W, each gather ray escapes (weight rho)."""
    sc = SceneModel()
    sc.world = np.asarray(world, np.float32)
    m = sc.materials.add("ground", base_color=(rho,) * 3, specular=0.0)
    sc.add_mesh(quad((0, 0, 0), (100, 0, 0), (0, 100, 0)), m)
    ctx = build(sc)
    cam = Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), fov_deg=40, width=4, height=4)
    st = RenderSettings(pixel_samples=4, gather_m=4, gather_n=8, light_samples=1, seed=0, threads=1)
    res = render_image(ctx, cam, st)
    expected = rho * np.asarray(world)
    # every gather ray carries exactly rho * W: no noise beyond float rounding
    np.testing.assert_allclose(res.combined, np.broadcast_to(expected, (4, 4, 3)), rtol=1e-4)
    gathered = res.passes["indirect"] + res.passes["caustics"]
    np.testing.assert_allclose(gathered, np.broadcast_to(expected, (4, 4, 3)), rtol=1e-4)
    for c in ("emission", "environment", "direct", "specular", "transmission"):
        np.testing.assert_array_equal(res.passes[c], 0.0)


def test_environment_seen_directly():
    sc = SceneModel()
    sc.world = np.array([0.25, 0.5, 1.0], np.float32)
    ctx = build(sc)
    cam = Camera.look_at((0, 0, 0), (0, 0, 1), up=(0, 1, 0), width=3, height=5)
    res = render_image(ctx, cam, RenderSettings(pixel_samples=2, threads=1))
    np.testing.assert_allclose(res.passes["environment"], np.broadcast_to(sc.world, (5, 3, 3)), rtol=1e-6)
    np.testing.assert_allclose(res.combined, res.passes["environment"], rtol=1e-6)


def emitter(sc, center, hu, hv, le):
    m = sc.materials.add("lamp", base_color=(0, 0, 0), emission=(le,) * 3, specular=0.0)
    sc.add_mesh(quad(center, hu, hv), m, name="Lamp")


@pytest.mark.parametrize("base", [(1.0, 1.0, 1.0), (0.64, 0.81, 0.25)])
def test_glass_slab_transmission(base):
    """Normal incidence through two interfaces: T^2 sum R^2k = (1-R)/(1+R) with R = 0.04.

    Each camera ray ends at the lamp (Le) or escapes (0), so the mean over 8 x 8 x 64 = 4096 rays
    has a binomial standard error of 0.42 %; 2 % is about 5 of them (and the truncation by
    glossy_bounces = 4 costs R^6 ~ 4e-9).
    """
    le = 2.0
    sc = SceneModel()
    g = sc.materials.add("glass", base_color=base, transmission=1.0, ior=1.5, roughness=0.0)
    sc.add_mesh(quad((0, 0, 1.0), (5, 0, 0), (0, 5, 0)), g, name="Top")       # normal +Z (outward)
    sc.add_mesh(quad((0, 0, 0.9), (0, 5, 0), (5, 0, 0)), g, name="Bottom")    # normal -Z (outward)
    emitter(sc, (0, 0, 0), (5, 0, 0), (0, 5, 0), le)
    ctx = build(sc)
    cam = Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), fov_deg=10, width=8, height=8)
    st = RenderSettings(pixel_samples=64, gather_m=1, gather_n=1, light_samples=1, seed=5, threads=1)
    res = render_image(ctx, cam, st)
    R = 0.04
    # each refraction tints by sqrt(base), so every path in and out is tinted by the base colour
    expected = le * (1 - R) / (1 + R) * np.asarray(base)
    comb = res.combined
    np.testing.assert_allclose(comb.mean(axis=(0, 1)), expected, rtol=0.02)
    np.testing.assert_allclose(comb, res.passes["transmission"], rtol=1e-6)
    for c in ("emission", "specular", "direct", "indirect", "caustics", "environment"):
        np.testing.assert_array_equal(res.passes[c], 0.0)
    # each pixel: 64 binomial rays, sd 3.3 %
    np.testing.assert_allclose(comb, np.broadcast_to(expected, comb.shape), rtol=0.17)


def test_mirror_shows_emitter_with_schlick():
    le = 2.0
    c = np.array([0.9, 0.5, 0.2])
    sc = SceneModel()
    mir = sc.materials.add("mirror", base_color=c, metallic=1.0, roughness=0.0)
    sc.add_mesh(quad((0, 0, 0), (5, 0, 0), (0, 5, 0)), mir, name="Mirror")
    s2 = np.sqrt(0.5)
    emitter(sc, (4, 0, 4), (0, 3, 0), (-3 * s2, 0, 3 * s2), le)
    ctx = build(sc)
    cam = Camera.look_at((-3, 0, 3), (0, 0, 0), fov_deg=10, width=4, height=4)
    st = RenderSettings(pixel_samples=4, gather_m=1, gather_n=1, light_samples=1, seed=0, threads=1)
    res = render_image(ctx, cam, st)
    yy, xx = np.mgrid[0:4, 0:4]
    _, d = generate_rays(cam, xx.ravel() + 0.5, yy.ravel() + 0.5)
    cos_i = -d[:, 2].astype(np.float64)
    expected = le * (c + (1 - c) * (1 - cos_i[:, None]) ** 5)   # c at normal incidence
    np.testing.assert_allclose(res.passes["specular"].reshape(-1, 3), expected, rtol=2e-3)
    np.testing.assert_allclose(res.combined, res.passes["specular"], rtol=1e-6)
    np.testing.assert_array_equal(res.passes["emission"], 0.0)
    assert np.all(np.abs(cos_i - s2) < 0.1)  # about 45 degrees: Schlick adds ~0.2 % of (1 - c)


def caustic_scene(rho=0.5, P=100.0, r=1.0, h_light=1.2, h_mirror=2.3):
    sc = SceneModel()
    f = sc.materials.add("floor", base_color=(rho,) * 3, specular=0.0)
    sc.add_mesh(quad((0, 0, 0), (20, 0, 0), (0, 20, 0)), f, name="Floor")
    m = sc.materials.add("mirror", base_color=(1, 1, 1), metallic=1.0, roughness=0.0)
    sc.add_mesh(quad((0, 0, h_mirror), (0, 20, 0), (20, 0, 0)), m, name="Mirror")  # facing down
    sc.lights.add(POINT, position=(0, 0, h_light), power=(P,) * 3, radius=r, soft_falloff=False)
    return sc


def caustic_expected(rho=0.5, P=100.0, r=1.0, h_light=1.2, h_mirror=2.3):
    L = P / (4 * np.pi * np.pi * r * r)
    d_img = 2 * h_mirror - h_light  # distance to the mirror image of the light centre
    return rho / np.pi * np.pi * L * (r / d_img) ** 2, rho / np.pi * np.pi * L * (r / h_light) ** 2


def test_caustic_through_mirror_gather():
    """The floor sees the light's mirror image (radius r at d_img): a full cone of sin^2 = (r/d_img)^2.

    The image sits at the zenith, so it covers the gather rows with u1 < sin^2 = 0.0865: only the
    boundary row of 64 cells is random (SE 0.5 %), the tolerance 3 % is 5 of them.
    """
    ctx = build(caustic_scene())
    s = surface_below(ctx, [(0.0, 0.0, 0.0)])
    # the gather carries the caustic where the caustic cache is off (tests/core/test_caustics.py: on)
    st = RenderSettings(gather_m=128, gather_n=64, diffuse_bounces=1, caustic_photons=0)
    rng = np.random.default_rng(0)
    u1, u2 = gather_cells(st, np.zeros(1, np.int64), 1, rng)
    assert u1.shape == (1, 128 * 64)
    ind, caus = indirect_gather(ctx, st, s, u1, u2, rng, None)
    expected, _ = caustic_expected()
    np.testing.assert_allclose(caus[0], expected, rtol=0.03)
    assert np.all(ind[0] >= 0)


def test_caustic_pass_through_shade_pixels():
    ctx = build(caustic_scene())
    cam = Camera.look_at((1.0, 0, 0.5), (0, 0, 0), fov_deg=0.5, width=1, height=1)
    st = RenderSettings(pixel_samples=1, gather_m=128, gather_n=64, light_samples=256, diffuse_bounces=1, seed=2)
    out = shade_pixels(ctx, st, cam, np.array([0]), np.array([0]), np.random.default_rng(2))
    caus, direct = caustic_expected()
    np.testing.assert_allclose(out["caustics"][0], caus, rtol=0.03)
    # direct from the sphere seen at its full size: 256 samples over a cone, cos varies by < 20 %
    np.testing.assert_allclose(out["direct"][0], direct, rtol=0.02)
    assert out["emission"][0].max() == 0 and out["specular"][0].max() == 0


def test_continue_paths_no_double_counting_and_background():
    """A gather ray that hits an emitter directly adds nothing (next-event estimation covers it);
    a ray that escapes carries the background."""
    sc = SceneModel()
    sc.world = np.array([0.2, 0.4, 0.8], np.float32)
    emitter(sc, (0, 0, 5), (1, 0, 0), (0, 1, 0), 3.0)
    ctx = build(sc)
    st = RenderSettings(diffuse_bounces=4)
    o = np.array([[0, 0, 0], [0, 0, 0], [0.5, 0.5, 10]], np.float32)
    d = np.array([[0, 0, 1], [0, 1, 0], [0, 0, 1]], np.float32)
    ind, caus = continue_paths(ctx, st, o, d, np.random.default_rng(0), None)
    assert ind.shape == caus.shape == (3, 3)
    # ray 0: straight into the (black) lamp, whose back side faces the sky: nothing at all
    np.testing.assert_array_equal(ind[0] + caus[0], 0.0)
    # rays 1, 2: the sky
    np.testing.assert_allclose(ind[1:] + caus[1:], np.tile(sc.world, (2, 1)), rtol=1e-6)


def test_continue_paths_mirror_into_lamp_is_caustic():
    le = 3.0
    sc = SceneModel()
    sc.world = np.array([0.1, 0.1, 0.1], np.float32)
    emitter(sc, (3, 0, 5), (1, 0, 0), (0, 1, 0), le)  # horizontal lamp above the mirror
    c = np.array([0.9, 0.6, 0.3])
    mir = sc.materials.add("mirror", base_color=c, metallic=1.0, roughness=0.0)
    s2 = np.sqrt(0.5)
    sc.add_mesh(quad((3, 0, 2), (0, 2, 0), (2 * s2, 0, 2 * s2)), mir, name="Mirror")  # normal (-1, 0, 1)/sqrt 2
    ctx = build(sc)
    st = RenderSettings(diffuse_bounces=4, caustic_photons=0)  # the paths' caustics (the cache off)
    o = np.array([[0, 0, 2], [0, 0, 2.6]], np.float32)
    d = np.array([[1, 0, 0], [1, 0, 0]], np.float32)
    ind, caus = continue_paths(ctx, st, o, d, np.random.default_rng(0), None)
    F = c + (1 - c) * (1 - s2) ** 5  # Schlick at 45 degrees
    # ray 0 meets the mirror at x = 3, ray 1 at x = 3.6; both go up into the lamp (|x - 3| <= 1)
    np.testing.assert_allclose(caus, le * np.tile(F, (2, 1)), rtol=1e-5)
    np.testing.assert_array_equal(ind, 0.0)
    # a ray reflected past the lamp reaches the sky: still a pure delta chain
    o2 = np.array([[0, 1.5, 2]], np.float32)
    ind2, caus2 = continue_paths(ctx, st, o2, d[:1], np.random.default_rng(0), None)
    np.testing.assert_allclose(caus2[0], 0.1 * F, rtol=1e-5)
    np.testing.assert_array_equal(ind2, 0.0)


def small_scene():
    sc = furnace_scene(le=0.2)
    sc.lights.add(POINT, position=(0.2, 0.1, 0.5), power=(20, 20, 20), radius=0.1)
    return sc


def test_determinism_same_seed_same_image():
    ctx = build(small_scene())
    cam = Camera.look_at((-0.5, 0, 0), (1, 0, 0), fov_deg=60, width=8, height=8)
    st = RenderSettings(pixel_samples=2, gather_m=4, gather_n=4, light_samples=2, tile_size=4, threads=2, seed=7)
    a = render_image(ctx, cam, st)
    b = render_image(ctx, cam, st)
    for comp in COMPONENTS:
        np.testing.assert_array_equal(a.passes[comp], b.passes[comp])
    c = render_image(ctx, cam, st.with_(seed=8))
    assert not np.array_equal(a.combined, c.combined)
    # single-threaded tiles give the same image as two workers
    d = render_image(ctx, cam, st.with_(threads=1))
    np.testing.assert_array_equal(a.combined, d.combined)


def kitchen_sink():
    sc = SceneModel()
    sc.world = np.array([0.1, 0.2, 0.3], np.float32)
    floor = sc.materials.add("floor", base_color=(0.6, 0.6, 0.6), specular=0.5, roughness=0.5)
    sc.add_mesh(quad((0, 0, 0), (3, 0, 0), (0, 3, 0)), floor, name="Floor")
    emitter(sc, (-1.5, 1.5, 0.5), (0.5, 0, 0), (0, 0, 0.5), 4.0)
    wall = sc.materials.add("wall", base_color=(0.7, 0.7, 0.7), specular=0.0)
    sc.add_mesh(quad((0, 3, 0.4), (3, 0, 0), (0, 0, 0.4)), wall, name="Wall")
    mir = sc.materials.add("mirror", base_color=(0.9, 0.9, 0.9), metallic=1.0, roughness=0.0)
    sc.add_mesh(quad((1.5, 1.5, 0.7), (0.7, 0, 0), (0, 0.3, 0.6)), mir, name="Mirror")
    gl = sc.materials.add("glass", base_color=(1, 1, 1), transmission=1.0, ior=1.5)
    sc.add_mesh(quad((0, -1, 0.5), (0.6, 0, 0), (0, 0, 0.4)), gl, name="Glass")
    sc.lights.add(POINT, position=(0, 0, 2), power=(50, 50, 50), radius=0.2)
    return sc


def test_passes_add_up_to_combined():
    assert list(PASSES) == ALL_PASSES and list(COMPONENTS) == ALL_PASSES
    ctx = build(kitchen_sink())
    cam = Camera.look_at((0, -5, 3), (0, 0.5, 0.3), fov_deg=70, width=12, height=10)
    st = RenderSettings(pixel_samples=2, gather_m=4, gather_n=8, light_samples=2, tile_size=8, threads=2, seed=1)
    res = render_image(ctx, cam, st)
    total = np.zeros((10, 12, 3), np.float64)
    for name in ALL_PASSES:
        p = res.passes[name]
        assert p.shape == (10, 12, 3) and p.dtype == np.float32
        assert np.isfinite(p).all() and (p >= 0).all()
        assert p.max() > 0, name  # every component shows up in this scene
        total += p
    np.testing.assert_allclose(res.combined, total, rtol=1e-5, atol=1e-7)
    assert res.combined.dtype == np.float32
    # and shade_pixels' components are what render_image stores (one tile, same rng)
    yy, xx = np.mgrid[0:8, 0:8]
    out = shade_pixels(ctx, st, cam, xx.ravel(), yy.ravel(), np.random.default_rng([st.seed, 0]))
    for name in ALL_PASSES:
        np.testing.assert_allclose(out[name].reshape(8, 8, 3), res.passes[name][:8, :8], rtol=1e-5, atol=1e-7)


def test_cancel_raises():
    ctx = build(small_scene())
    cam = Camera.look_at((-0.5, 0, 0), (1, 0, 0), width=8, height=8)
    for threads in (1, 2):
        st = RenderSettings(pixel_samples=1, gather_m=2, gather_n=2, tile_size=4, threads=threads)
        with pytest.raises(Cancelled):
            render_image(ctx, cam, st, cancel=lambda: True)
    # cancelling after the first tile stops before the last one
    calls = []
    st = RenderSettings(pixel_samples=1, gather_m=2, gather_n=2, tile_size=4, threads=1)
    with pytest.raises(Cancelled):
        render_image(ctx, cam, st, progress=lambda d, t: calls.append(d), cancel=lambda: len(calls) >= 1)
    assert calls == [1]


@pytest.mark.parametrize("threads", [1, 2])
def test_progress_reaches_total(threads):
    ctx = build(small_scene())
    cam = Camera.look_at((-0.5, 0, 0), (1, 0, 0), width=10, height=6)
    st = RenderSettings(pixel_samples=1, gather_m=2, gather_n=2, light_samples=1, tile_size=4, threads=threads)
    calls = []
    res = render_image(ctx, cam, st, progress=lambda done, total: calls.append((done, total)))
    assert calls == [(i, 6) for i in range(1, 7)]  # 3 x 2 tiles of 4 px
    assert res.stats["tiles"] == 6 and res.stats["width"] == 10 and res.stats["height"] == 6
    assert res.stats["rays"] > 0
    assert res.combined.shape == (6, 10, 3)


def test_direct_light_samples_average():
    """direct_light with k stratified samples returns the mean, not the sum, of the k estimates."""
    sc = SceneModel()
    m = sc.materials.add("floor", base_color=(0.5,) * 3, specular=0.0)
    sc.add_mesh(quad((0, 0, 0), (10, 0, 0), (0, 10, 0)), m)
    sc.lights.add(POINT, position=(0, 0, 2), power=(100,) * 3, radius=0.0)
    ctx = build(sc)
    s = surface_below(ctx, [(0, 0, 0), (1, 0, 0)])
    expected = 0.5 / np.pi * 100 / (4 * np.pi * np.array([4.0, 5.0])) * np.array([1.0, 2 / np.sqrt(5)])
    for k in (1, 4, 9, 16):
        out = direct_light(ctx, s, np.random.default_rng(0), samples_per_light=k)
        np.testing.assert_allclose(out[:, 0], expected, rtol=1e-5)


# -- the compiled passes against their numpy oracles (tests/core/oracles/integrator.py) ---------------
def _room_camera(width=48, height=36):
    return Camera.look_at((0.0, -0.95, 1.0), (0.0, 1.0, 0.7), fov_deg=70, width=width, height=height)


@pytest.mark.parametrize("kind, soft, radius, glossy", [
    ("POINT", False, 0.4, False),   # a sphere light (Cornell Box 1's)
    ("POINT", True, 0.05, True),    # a disk with soft falloff, GGX lobes
    ("POINT", False, 0.0, True),    # a true point
    ("SPOT", True, 0.1, True),
    ("SPOT", False, 0.0, False),
])
def test_next_event_estimation_matches_its_oracle(kind, soft, radius, glossy):
    from ilv_engine.scene import LIGHT_KIND_NAMES

    sc = _room()
    L = sc.lights
    L.kind[0], L.soft_falloff[0], L.radius[0] = LIGHT_KIND_NAMES[kind], soft, radius
    if kind == "SPOT":
        L.direction[0] = np.array([0.2, 0.1, -1.0]) / np.linalg.norm([0.2, 0.1, -1.0])
        L.spot_size[0], L.spot_blend[0] = 1.2, 0.3
    if glossy:
        sc.materials.specular[:], sc.materials.roughness[:] = 0.5, 0.3
    ctx = build(sc)
    yy, xx = np.mgrid[0:36, 0:48]
    o, d = generate_rays(_room_camera(), xx.ravel() + 0.5, yy.ravel() + 0.5)
    s = surface_at(ctx, o, d, ctx.tracer.intersect(o, d))
    for k in (1, 16):
        a = oracle.direct_light(ctx, s, np.random.default_rng(1), k)
        b = direct_light(ctx, s, np.random.default_rng(1), k)
        assert a.max() > 0 and (a == 0).any() if kind == "SPOT" else a.min() >= 0
        # the same random numbers, float32 in another order: equal to a few ulps of the brightest
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5 * a.max())


def _room(glossy_block=False):
    """A closed room with a block (red diffuse, or blue glossy) and a small point light (test_session's room)."""
    sc = SceneModel()
    w = sc.materials.add("wall", base_color=(0.7, 0.7, 0.7), specular=0.0)
    if glossy_block:
        b = sc.materials.add("glossy", base_color=(0.3, 0.5, 0.8), roughness=0.25, specular=0.8)
    else:
        b = sc.materials.add("red", base_color=(0.8, 0.2, 0.2), specular=0.0)
    sc.add_mesh(box((-1, -1, 0), (1, 1, 2)), w, name="Room")
    sc.add_mesh(box((-0.4, -0.2, 0), (0.1, 0.3, 0.7)), b, name="Block")
    sc.lights.add(POINT, position=(0.3, -0.2, 1.7), power=(60.0,) * 3, radius=0.05)
    return sc


def _glossy_room():
    """The test room with a glossy block and a spot light beside the point light."""
    from ilv_engine.scene import SPOT

    sc = _room(glossy_block=True)
    sc.lights.add(SPOT, position=(-0.5, 0.5, 1.8), direction=(0.2, -0.3, -1.0), power=(40.0,) * 3, radius=0.1)
    return sc


def _delta_room():
    """The glossy room with a glass block, a mirror panel, an area light and a lamp (emitters seen
    through delta events: caustic chains)."""
    from ilv_engine.scene import AREA

    sc = _glossy_room()
    gl = sc.materials.add("glass", base_color=(0.9, 0.95, 1.0), transmission=1.0, ior=1.5, roughness=0.0)
    sc.add_mesh(box((0.3, 0.2, 0.05), (0.7, 0.6, 0.5)), gl, name="Glass")  # off the floor: no coplanar faces
    mir = sc.materials.add("mirror", base_color=(0.9, 0.8, 0.7), metallic=1.0, roughness=0.0)
    sc.add_mesh(quad((0.0, 0.99, 1.0), (0.6, 0, 0), (0, 0, 0.5)), mir, name="Mirror")
    emitter(sc, (-0.4, 0.0, 1.99), (0.5, 0, 0), (0, 0.6, 0), 5.0)
    sc.lights.add(AREA, position=(0.5, 0.4, 1.9), direction=(0, 0, -1), power=(30.0,) * 3, size_u=0.6, size_v=0.6)
    return sc


def _gather_rays(ctx, rng, n=6000):
    """Cosine-distributed rays leaving the room's surfaces seen from the camera (gather rays)."""
    from ilv_engine.sampling import cosine_hemisphere, to_world
    from ilv_engine.tracer import offset_origin

    o, d = generate_rays(_room_camera(64, 48), rng.random(n) * 64, rng.random(n) * 48)
    hits = ctx.tracer.intersect(o, d)
    a = oracle.surface_at(ctx, o, d, hits)
    b = surface_at(ctx, o, d, hits)
    for name in ("p", "ng", "ns", "ng_raw", "ns_raw", "mat", "wo", "prim"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    keep = np.nonzero(~ctx.materials.delta[b.mat])[0]  # gather rays leave non-delta vertices
    p, ng, ns = b.p[keep], b.ng[keep], b.ns[keep]
    wi = to_world(cosine_hemisphere(rng.random(len(p)), rng.random(len(p))).astype(np.float32), ns)
    wi = wi.astype(np.float32)
    return offset_origin(p, ng, wi), wi


def _both_continuations(ctx, org, wi, st):
    out = []
    for fn in (oracle.continue_paths, continue_paths):
        first = np.empty(len(org), np.float32)
        prim = np.empty(len(org), np.int32)
        ind, caus = fn(ctx, st, org, wi, np.random.default_rng(9), None, first_hit=first, first_prim=prim)
        out.append((ind, caus, first, prim))
    return out


def test_surfaces_and_path_continuation_match_their_oracles(rng):
    ctx = build(_glossy_room())
    assert not ctx.materials.delta.any() and ctx.materials.spec_on.any()
    org, wi = _gather_rays(ctx, rng)
    # gather rays from those points through several bounces (Russian roulette from the third)
    (ia, ca, fa, pa), (ib, cb, fb, pb) = _both_continuations(ctx, org, wi, RenderSettings(diffuse_bounces=4))
    np.testing.assert_array_equal(fa, fb)
    np.testing.assert_array_equal(pa, pb)
    assert not ca.any() and not cb.any()  # no delta material: no caustic paths
    assert ia.mean() > 0
    # the same random numbers in the same order: each path's radiance agrees to float rounding
    close = np.all(np.abs(ia - ib) <= 1e-4 * (np.abs(ia) + 1e-3), axis=1)
    assert close.mean() > 0.999
    np.testing.assert_allclose(ia.mean(axis=0), ib.mean(axis=0), rtol=1e-4)


def test_path_continuation_through_glass_and_mirrors_matches_its_oracle(rng):
    """One compiled form serves scenes with delta materials: glass and a mirror refract and reflect
    gather rays into lamps and lights (caustics) and on to further surfaces."""
    ctx = build(_delta_room())
    assert ctx.materials.glass.any() and ctx.materials.mirror.any()
    org, wi = _gather_rays(ctx, rng)
    st = RenderSettings(diffuse_bounces=4, caustic_photons=0)  # the oracle's paths carry the caustics
    (ia, ca, fa, pa), (ib, cb, fb, pb) = _both_continuations(ctx, org, wi, st)
    np.testing.assert_array_equal(fa, fb)
    np.testing.assert_array_equal(pa, pb)
    delta_first = ctx.materials.delta[ctx.scene.material_index[pa[pa >= 0]]]
    assert delta_first.mean() > 0.05  # many gather rays meet glass or the mirror first
    assert (ca.sum(axis=1) > 0).sum() > 10 and ia.mean() > 0  # caustic paths, and indirect ones
    for a, b in ((ia, ib), (ca, cb)):
        close = np.all(np.abs(a - b) <= 1e-4 * (np.abs(a) + 1e-3), axis=1)
        assert close.mean() > 0.999
    np.testing.assert_allclose(ia.mean(axis=0), ib.mean(axis=0), rtol=1e-4)
    np.testing.assert_allclose(ca.mean(axis=0), cb.mean(axis=0), rtol=1e-4)
