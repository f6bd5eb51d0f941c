"""The world as radiance over directions (``environment.Environment``) and as a light: its
equirectangular orientation and rotation, its importance sampling (samples against pdf), and its
next-event estimation with MIS (a furnace, a sun in an HDRI). The orientation against a Cycles
render is ``tests/blender/test_environment_cycles.py``."""
import numpy as np
import pytest

from core_util import build, mc_close, quad, surface_below
from ilv_engine import materials as bsdf
from ilv_engine.environment import Environment, cell_luminance
from ilv_engine.integrator import continue_paths, direct_light, render_image, shade_pixels
from ilv_engine.lights import ENV_LIGHT
from ilv_engine.sampling import dot
from ilv_engine.scene import Camera, SceneModel
from ilv_engine.settings import RenderSettings
from ilv_engine.textures.images import ImageTexture, lookup
from ilv_engine.tracer import offset_origin


def image(px):
    """An ImageTexture of linear float pixels (H, W, 3 or 4), row 0 = the bottom."""
    px = np.asarray(px, np.float32)
    if px.shape[2] == 3:
        px = np.concatenate([px, np.ones(px.shape[:2] + (1,), np.float32)], axis=2)
    return ImageTexture.from_pixels("map", px.ravel(), px.shape[1], px.shape[0], is_float=True, srgb=False)


def direction(u, v):
    """The world direction of texture coordinate (u, v) without rotation (Cycles' inverse mapping)."""
    phi, theta = np.pi - 2 * np.pi * np.asarray(u), np.pi * (1 - np.asarray(v))
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)


def rot_z(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def uniform_sphere(n, rng):
    z = 1 - 2 * rng.random(n)
    phi = 2 * np.pi * rng.random(n)
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


@pytest.fixture(scope="module")
def varied():
    """A 32 x 16 map, every pixel between 0.2 and 2 (so the pdf is positive everywhere)."""
    rng = np.random.default_rng(5)
    return image(0.2 + 1.8 * rng.random((16, 32, 3)))


# -- orientation ---------------------------------------------------------------------------------

def test_equirectangular_axes():
    """+X looks at the image's centre column, +Y a quarter to its left, -Y a quarter to its right,
    -X at the seam (left edge just toward +Y, right edge just toward -Y), the zenith at its top
    row, the nadir at its bottom one (Cycles' convention)."""
    W, H = 8, 4
    px = np.zeros((H, W, 3), np.float32)
    px[..., 0] = np.arange(W)[None, :]  # column index
    px[..., 1] = np.arange(H)[:, None]  # row index, 0 = bottom
    env = Environment.equirect(image(px), 1.0, interpolation="Closest")
    eps = 0.3  # above / below the horizon, inside a row
    d = np.array([[1, 0, 0.05], [0, 1, 0.05], [0, -1, 0.05], [-1, 0.01, 0.05], [-1, -0.01, 0.05],
                  [0.01, 0, 1], [0.01, 0, -1], [1, 0, -eps]])  # (exactly at a pole v = 1 wraps: REPEAT)
    L = env.radiance(d)
    np.testing.assert_array_equal(L[:, 0], [4, 2, 6, 0, 7, L[5, 0], L[6, 0], 4])  # u = 0.5, 0.25, 0.75, 0+, 1-
    np.testing.assert_array_equal(L[:, 1], [2, 2, 2, 2, 2, 3, 0, 1])               # v = 1 - theta / pi


def test_strength_scales_and_rotation_turns_the_map(varied):
    """A Mapping rotation R looks the texture up at R d: rotated by 90 degrees about Z, the colour
    seen along +X is the unrotated one along +Y (the map turns), for every direction."""
    rng = np.random.default_rng(0)
    d = uniform_sphere(1000, rng)
    plain = Environment.equirect(varied, 1.0)
    turned = Environment.equirect(varied, 2.5, rotation=rot_z(90))
    np.testing.assert_allclose(turned.radiance(d), 2.5 * plain.radiance(d @ rot_z(90).T), rtol=1e-5)
    np.testing.assert_allclose(turned.radiance([[1, 0, 0.2]]), 2.5 * plain.radiance([[0, 1, 0.2]]), rtol=1e-5)
    assert not np.allclose(turned.radiance(d), 2.5 * plain.radiance(d), rtol=1e-2)
    # the rotated world's samples and pdf turn with it
    wi, p = turned.sample(rng.random(2000), rng.random(2000))
    np.testing.assert_allclose(turned.pdf(wi), p, rtol=1e-6)
    np.testing.assert_allclose(plain.pdf(wi @ rot_z(90).T), p, rtol=1e-6)
    assert turned.digest != Environment.equirect(varied, 2.5).digest
    assert turned.digest == Environment.equirect(varied, 2.5, rotation=rot_z(90)).digest


# -- importance sampling -------------------------------------------------------------------------

def test_pdf_integrates_to_one(varied):
    """Over the sphere, by Monte Carlo with uniform directions, and exactly over the table's cells."""
    bright = np.asarray(varied.data[..., :3]).copy()
    bright[10, 5] = 400.0  # a hot pixel does not unbalance it
    for env in (Environment.equirect(varied, 1.0), Environment.equirect(image(bright), 3.0, rotation=rot_z(30))):
        v = 4 * np.pi * env.pdf(uniform_sphere(400_000, np.random.default_rng(1)))
        mc_close(v, 1.0)
        t = env._sampling_table()
        omega = np.diff(t["z_edges"]) * 2 * np.pi / t["pdf"].shape[1]
        assert (t["pdf"] * omega[:, None]).sum() == pytest.approx(1.0, rel=1e-12)


def test_sample_histogram_matches_pdf():
    """Samples of a Closest map (its table's cells are its pixels) fall into each cell as often as
    the pdf there times the cell's solid angle says (chi-square over 512 cells, one dof each)."""
    rng = np.random.default_rng(2)
    W, H = 32, 16
    px = rng.random((H, W, 3)) ** 3
    px[3, 7] = 0.0  # an empty cell: never sampled
    env = Environment.equirect(image(px), 1.0, interpolation="Closest")
    N = 500_000
    wi, p = env.sample(rng.random(N), rng.random(N))
    np.testing.assert_array_equal(env.pdf(wi), p)  # the pdf of the sample is the pdf at its direction
    u = (np.arctan2(wi[:, 1], wi[:, 0]) - np.pi) / (-2 * np.pi)
    v = 1 - np.arccos(np.clip(wi[:, 2], -1, 1)) / np.pi
    counts = np.zeros((H, W))
    np.add.at(counts, (np.minimum((v * H).astype(int), H - 1), np.minimum((u * W).astype(int), W - 1)), 1)
    uc, vc = (np.arange(W) + 0.5) / W, (np.arange(H) + 0.5) / H
    centre = direction(*np.meshgrid(uc, vc)).reshape(-1, 3)
    z_edges = np.cos(np.pi * (1 - np.arange(H + 1) / H))
    omega = np.diff(z_edges)[:, None] * (2 * np.pi / W) * np.ones((1, W))
    expected = N * env.pdf(centre).reshape(H, W) * omega
    assert counts[3, 7] == 0 and expected[3, 7] == 0
    ok = expected > 0
    chi2 = ((counts[ok] - expected[ok]) ** 2 / expected[ok]).sum()
    dof = ok.sum()
    assert chi2 < dof + 5 * np.sqrt(2 * dof), f"chi2 {chi2:.0f} over {dof} cells"


def test_light_samples_estimate_integrals(varied):
    """E[g(w) L(w) / pdf(w)] over the map's samples = the integral of g L over the sphere (a fine
    uniform-direction estimate), for a constant g and a cosine lobe: the samples are distributed
    by the pdf inside cells too (Linear interpolation, a rotated map)."""
    env = Environment.equirect(varied, 1.0, rotation=rot_z(40) @ np.array([[1, 0, 0], [0, 0.8, -0.6], [0, 0.6, 0.8]]))
    rng = np.random.default_rng(3)
    N = 400_000
    wi, p = env.sample(rng.random(N), rng.random(N))
    d = uniform_sphere(N, rng)
    for g in (lambda w: np.ones(len(w)), lambda w: np.maximum(w[:, 2], 0)):
        est = g(wi) * env.radiance(wi)[:, 1] / p
        ref = 4 * np.pi * g(d) * env.radiance(d)[:, 1]
        m_ref, se_ref = ref.mean(), ref.std() / np.sqrt(N)
        m, se = est.mean(), est.std() / np.sqrt(N)
        assert abs(m - m_ref) < 5 * np.hypot(se, se_ref), (m, m_ref)
        assert se < se_ref  # importance sampling pays off


def test_constant_and_black_worlds():
    """A constant world samples the sphere uniformly and is no light (Cycles disables the
    background light of a world that does not vary); a black one of either kind is black."""
    env = Environment.constant((0.2, 0.4, 0.8))
    rng = np.random.default_rng(4)
    wi, p = env.sample(rng.random(1000), rng.random(1000))
    np.testing.assert_allclose(np.linalg.norm(wi, axis=1), 1, atol=1e-6)
    np.testing.assert_allclose(p, 1 / (4 * np.pi))
    np.testing.assert_allclose(env.pdf(wi), 1 / (4 * np.pi))
    np.testing.assert_array_equal(env.radiance(wi), np.tile(np.float32([0.2, 0.4, 0.8]), (1000, 1)))
    assert not env.is_black and not env.importance_sampled
    sc = SceneModel()
    sc.world = np.array([0.2, 0.4, 0.8], np.float32)
    assert ENV_LIGHT not in build(sc).lights.ids
    for black in (Environment.constant((0, 0, 0)), Environment.equirect(image(np.zeros((4, 8, 3))), 5.0),
                  Environment.equirect(image(np.ones((4, 8, 3))), 0.0)):
        assert black.is_black and not black.importance_sampled
        sc = SceneModel()
        sc.environment = black
        lights = build(sc).lights
        assert ENV_LIGHT not in lights.ids and len(lights) == 0 and not lights.samples_environment
    sc = SceneModel()
    sc.environment = Environment.equirect(image(np.ones((4, 8, 3))), 1.0)
    lights = build(sc).lights
    assert lights.ids == [ENV_LIGHT] and lights.samples_environment
    p = np.zeros((3, 3), np.float32)
    wi, dist, contrib = lights.sample(ENV_LIGHT, p, rng.random(6), rng.random(6), per_point=2)
    assert wi.shape == contrib.shape == (6, 3) and np.isinf(dist).all()
    np.testing.assert_allclose(contrib, 4 * np.pi, rtol=1e-4)  # L / pdf of a uniform map


def test_bad_input_gives_clear_errors(varied):
    with pytest.raises(ValueError, match="rotation"):
        Environment.equirect(varied, 1.0, rotation=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="rotation"):
        Environment.equirect(varied, 1.0, rotation=np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="strength"):
        Environment.equirect(varied, float("nan"))
    with pytest.raises(ValueError, match="interpolation"):
        Environment.equirect(varied, 1.0, interpolation="Sharp")
    with pytest.raises(ValueError, match="image"):
        Environment.equirect(None, 1.0)


def test_large_map_table_is_downsampled():
    """A map larger than 2048 x 1024 gets a 2048 x 1024 table of block means; its lookups stay at
    full resolution, and a small hot spot is still found by the samples."""
    px = np.full((1200, 4000, 3), 0.01, np.float32)
    px[900:903, 1000:1003] = 1000.0
    env = Environment.equirect(image(px), 1.0)
    t = env._sampling_table()
    assert t["pdf"].shape == (1024, 2048)
    rng = np.random.default_rng(6)
    wi, p = env.sample(rng.random(20000), rng.random(20000))
    hot = env.radiance(wi)[:, 0] > 100
    assert hot.mean() > 0.1  # a tenth of the samples land on 9 of 4.8M pixels (uniform: 2e-6)
    np.testing.assert_array_equal(env.pdf(wi), p)


# -- next-event estimation and paths ----------------------------------------------------------------

def uv_sphere(center, radius, rings=16, segments=32):
    """Flat-shaded triangles of a UV sphere (outward facing)."""
    th = np.linspace(0, np.pi, rings + 1)
    ph = np.linspace(0, 2 * np.pi, segments + 1)
    P = np.stack([np.sin(th)[:, None] * np.cos(ph)[None], np.sin(th)[:, None] * np.sin(ph)[None],
                  np.cos(th)[:, None] * np.ones_like(ph)[None]], axis=-1) * radius + np.asarray(center)
    tris = []
    for i in range(rings):
        for j in range(segments):
            a, b, c, d = P[i, j], P[i + 1, j], P[i + 1, j + 1], P[i, j + 1]
            if i > 0:
                tris.append([a, b, d])
            if i < rings - 1:
                tris.append([b, c, d])
    return np.array(tris)


@pytest.mark.parametrize("rho", [0.5, 0.9])
def test_furnace_sphere_under_a_white_image_world(rho):
    """A diffuse sphere under a white image world of radiance 1: every point sees the whole
    hemisphere of radiance 1 (a convex object, flat facets), so L = rho exactly in expectation,
    all of it direct (next-event estimation of the world with MIS); the background reads 1."""
    sc = SceneModel()
    sc.environment = Environment.equirect(image(np.ones((8, 16, 3))), 1.0)
    m = sc.materials.add("white", base_color=(rho,) * 3, specular=0.0)
    sc.add_mesh(uv_sphere((0, 0, 0), 1.0), m)
    ctx = build(sc)
    cam = Camera.look_at((0, -4, 0.5), (0, 0, 0), fov_deg=40, width=16, height=16)
    st = RenderSettings(pixel_samples=2, gather_m=2, gather_n=4, light_samples=4, diffuse_bounces=1, seed=1, threads=1)
    yy, xx = np.mgrid[0:16, 0:16]
    xy = {}
    out = shade_pixels(ctx, st, cam, xx.ravel(), yy.ravel(), np.random.default_rng(0), sample_xy=xy)
    first = xy["t"].reshape(-1, 2)
    on = np.isfinite(first).all(axis=1)  # both samples of the pixel on the sphere
    off = ~np.isfinite(first).any(axis=1)
    assert on.sum() > 60 and off.sum() > 60
    total = sum(out[c] for c in out)
    mc_close(total[on, 1], rho)
    np.testing.assert_array_equal(out["indirect"][on], 0.0)  # the gather rays escape: nothing more
    np.testing.assert_allclose(out["environment"][off], 1.0, rtol=1e-6)


def sun_scene(occluder=True):
    """A grey floor under a sky of 0.1 with a 2 x 2-pixel sun of 1e4 toward +X at 45 degrees (a
    128 x 64 map), and a black roof at height 1 over x < 0: the floor is in its shadow for x < -1."""
    px = np.full((64, 128, 3), 0.1, np.float32)
    px[47:49, 63:65] = 1e4  # u around 0.5 (+X), v around 0.75 (elevation 45 degrees)
    sc = SceneModel()
    sc.environment = Environment.equirect(image(px), 1.0)
    floor = sc.materials.add("floor", base_color=(0.5, 0.5, 0.5), specular=0.0)
    sc.add_mesh(quad((0, 0, 0), (20, 0, 0), (0, 20, 0)), floor, name="Floor")
    if occluder:
        roof = sc.materials.add("roof", base_color=(0, 0, 0), specular=0.0)
        sc.add_mesh(quad((-10, 0, 1), (10, 0, 0), (0, 10, 0)), roof, name="Roof")
    return sc


def bsdf_only(ctx, s, rng):
    """The same Ldir by BSDF sampling alone: a cosine-weighted direction, the world if unblocked."""
    mt, rows = s.lobes(ctx.materials)
    n = len(s.p)
    wi, w, valid = bsdf.sample(mt, rows, s.ns, s.wo, rng.random(n), rng.random(n), rng.random(n))
    valid &= dot(s.ng, wi) > 0
    blocked = ctx.tracer.occluded(offset_origin(s.p, s.ng, wi), wi, np.full(n, np.inf, np.float32))
    return np.where((valid & ~blocked)[:, None], w * ctx.lights.environment.radiance(wi), 0.0)


def test_sun_in_hdri_sharp_shadow_and_low_variance():
    """Next-event estimation finds the sun: the floor's shadow edge is sharp (full light 0.3 from
    the edge at x = -1, the sky's light only 0.3 beyond it, half at the edge), and the estimate
    agrees with BSDF sampling alone at a hundredth of its variance or less."""
    ctx = build(sun_scene())
    rng = np.random.default_rng(8)
    xs = np.array([-1.6, -1.3, -1.0, -0.7, -0.4])
    K = 4000
    pts = np.repeat(np.stack([xs, np.zeros(len(xs)), np.zeros(len(xs))], axis=1), K, axis=0)
    s = surface_below(ctx, pts)
    nee = direct_light(ctx, s, rng, 1)[:, 1].reshape(len(xs), K)
    mean, se = nee.mean(axis=1), nee.std(axis=1) / np.sqrt(K)
    lit = 0.5 * (mean[3] + mean[4])
    assert abs(mean[3] - mean[4]) < 5 * np.hypot(se[3], se[4])  # both fully lit
    assert mean[0] < 1e-3 * lit and mean[1] < 1e-3 * lit       # both in the full shadow
    assert 0.3 * lit < mean[2] < 0.7 * lit                     # the penumbra's middle
    # BSDF sampling alone, 10 samples per point: the same mean, much more variance
    ref = np.stack([bsdf_only(ctx, s, rng)[:, 1].reshape(len(xs), K) for _ in range(10)], axis=1)
    ref = ref.reshape(len(xs), -1)
    for i in (2, 3, 4):
        assert abs(mean[i] - ref[i].mean()) < 5 * np.hypot(se[i], ref[i].std() / np.sqrt(ref.shape[1])), i
        assert nee[i].var() * 100 < ref[i].var(), (i, nee[i].var(), ref[i].var())


def test_escapes_after_non_delta_vertices_collect_nothing_of_an_image_world():
    """NEE covers the image world: a gather ray that escapes adds nothing; one reflected by a
    mirror into the sky brings the world along the reflected direction (a caustic path)."""
    sc = SceneModel()
    rng = np.random.default_rng(9)
    sc.environment = Environment.equirect(image(0.2 + rng.random((16, 32, 3))), 1.5)
    c = np.array([0.9, 0.6, 0.3])
    mir = sc.materials.add("mirror", base_color=c, metallic=1.0, roughness=0.0)
    s2 = np.sqrt(0.5)
    sc.add_mesh(quad((3, 0, 2), (0, 2, 0), (2 * s2, 0, 2 * s2)), mir, name="Mirror")  # normal (-1, 0, 1)/sqrt 2
    ctx = build(sc)
    o = np.array([[0, 0, 2], [0, 0, 0]], np.float32)
    d = np.array([[0.96, 0.28, 0], [0, 0.6, 0.8]], np.float32)
    ind, caus = continue_paths(ctx, RenderSettings(diffuse_bounces=4), o, d, rng, None)
    n = np.array([-s2, 0, s2])
    cos_i = -d[0] @ n
    r = d[0] + 2 * cos_i * n  # reflected up and sideways (away from the pole, where u is undefined)
    F = c + (1 - c) * (1 - cos_i) ** 5  # Schlick
    np.testing.assert_allclose(caus[0], F * ctx.lights.environment.radiance([r])[0], rtol=1e-4)
    np.testing.assert_array_equal(ind, 0.0)
    np.testing.assert_array_equal(caus[1], 0.0)


def test_camera_sees_the_image_world():
    """Camera rays that miss everything see ``radiance`` along their own directions."""
    sc = SceneModel()
    rng = np.random.default_rng(10)
    sc.environment = Environment.equirect(image(rng.random((16, 32, 3))), 2.0, rotation=rot_z(25))
    ctx = build(sc)
    cam = Camera.look_at((0, 0, 0), (1, 0.3, 0.2), fov_deg=60, width=6, height=4)
    st = RenderSettings(pixel_samples=3, threads=1)
    yy, xx = np.mgrid[0:4, 0:6]
    xy = {}
    out = shade_pixels(ctx, st, cam, xx.ravel(), yy.ravel(), np.random.default_rng(0), sample_xy=xy)
    expected = ctx.lights.environment.radiance(xy["d"]).reshape(-1, 3, 3).mean(axis=1)
    np.testing.assert_allclose(out["environment"], expected, rtol=1e-5)
    res = render_image(ctx, cam, st)
    assert res.combined.min() > 0 and np.allclose(res.combined, res.passes["environment"])


def test_byte_image_world_is_decoded_for_sampling():
    """An 8-bit sRGB map's table is built from its decoded (linear) values, as its lookups are."""
    rng = np.random.default_rng(11)
    px = np.concatenate([rng.random((8, 16, 3)), np.ones((8, 16, 1))], axis=2).astype(np.float32)
    byte = ImageTexture.from_pixels("b", px.ravel(), 16, 8, is_float=False, srgb=True)
    uc, vc = (np.arange(16) + 0.5) / 16, (np.arange(8) + 0.5) / 8
    uv = np.stack(np.meshgrid(uc, vc), axis=-1).reshape(-1, 2).astype(np.float32)
    linear = lookup(byte, uv, "Closest")[:, :3].reshape(8, 16, 3)
    lum = linear @ np.array([0.2126, 0.7152, 0.0722])
    np.testing.assert_allclose(cell_luminance(byte, "Closest"), lum, rtol=1e-5)
    np.testing.assert_allclose(cell_luminance(byte, "Closest"), cell_luminance(image(linear), "Closest"), rtol=1e-6)
