"""The alpha test (tracer.py with textures/shading.py's opacity): cut-outs let camera and shadow rays
through with probability 1 - alpha, fully transparent regions pass everything, opaque ones block."""
import numpy as np

from core_util import build, mc_close, quad, surface_below
from ilv_engine.integrator import direct_light, render_image
from ilv_engine.scene import POINT, Camera, SceneModel
from ilv_engine.settings import RenderSettings
from ilv_engine.textures.graph import Link, Node, ShaderGraph
from ilv_engine.textures.images import ImageTexture
from ilv_engine.tracer import MAX_ALPHA_LAYERS, Tracer


def planes(heights, half=1.0):
    return np.concatenate([quad((0, 0, z), (half, 0, 0), (0, half, 0)) for z in heights]).astype(np.float32)


def up_rays(n, seed=0, half=0.9):
    rng = np.random.default_rng(seed)
    o = np.column_stack([rng.uniform(-half, half, (n, 2)), np.zeros(n)]).astype(np.float32)
    return o, np.tile(np.array([0, 0, 1], np.float32), (n, 1))


def binomial_close(hits, p, nsig=5.0):
    n = len(hits)
    assert abs(hits.mean() - p) <= nsig * np.sqrt(p * (1 - p) / n), (hits.mean(), p)


def test_tracer_layers_pass_with_probability_one_minus_opacity():
    """Two cut-out planes of opacity 0.5 before an opaque one: 1/2, 1/4, 1/4 of the rays stop at
    each, for intersect and occluded alike; the answer is reproducible."""
    tris = planes([1, 2, 3])
    cut = np.array([1, 1, 1, 1, 0, 0], bool)
    asked = []

    def opacity(prim, bary, wo):
        asked.append(prim.copy())
        np.testing.assert_allclose(wo, np.tile([0, 0, -1.0], (len(prim), 1)))
        return np.full(len(prim), 0.5, np.float32)

    tr = Tracer(tris, threads=1, opacity=opacity, cutout=cut)
    o, d = up_rays(20000)
    h = tr.intersect(o, d)
    layer = h.prim // 2
    assert h.hit.all()
    binomial_close(layer == 0, 0.5)
    binomial_close(layer == 1, 0.25)
    np.testing.assert_allclose(h.t, layer + 1.0, rtol=1e-6)  # t along the original ray
    assert all(np.isin(a, [0, 1, 2, 3]).all() for a in asked)  # only cut-outs are asked about
    h2 = tr.intersect(o, d)
    np.testing.assert_array_equal(h.prim, h2.prim)
    np.testing.assert_array_equal(h.t, h2.t)
    # occluded: before the first plane nothing, up to 2.5 blocked by either cut-out, beyond: always
    assert not tr.occluded(o, d, np.full(len(o), 0.5, np.float32)).any()
    np.testing.assert_array_equal(tr.occluded(o, d, np.full(len(o), 2.5, np.float32)), layer <= 1)
    assert tr.occluded(o, d, np.full(len(o), np.inf, np.float32)).all()
    # tmax before the opaque plane: the rays that passed both cut-outs miss
    short = tr.intersect(o, d, np.full(len(o), 2.5, np.float32))
    np.testing.assert_array_equal(short.hit, layer <= 1)


def test_tracer_opaque_callback_changes_nothing():
    """Opacity 1 everywhere: the same hits as the tracer without an alpha test."""
    rng = np.random.default_rng(3)
    tris = (rng.uniform(-1, 1, (40, 1, 3)) + rng.uniform(-0.4, 0.4, (40, 3, 3))).astype(np.float32)
    o = rng.uniform(-2, 2, (3000, 3)).astype(np.float32)
    d = (rng.uniform(-1, 1, (3000, 3)) - o).astype(np.float32)
    plain = Tracer(tris, threads=1)
    alpha = Tracer(tris, threads=1, opacity=lambda prim, bary, wo: np.ones(len(prim), np.float32))
    a, b = plain.intersect(o, d), alpha.intersect(o, d)
    np.testing.assert_array_equal(a.prim, b.prim)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.u, b.u)
    tmax = np.full(len(o), 1.0, np.float32)
    np.testing.assert_array_equal(plain.occluded(o, d, tmax), alpha.occluded(o, d, tmax))


def test_tracer_layers_are_bounded():
    """70 fully transparent planes: a ray passes MAX_ALPHA_LAYERS - 1 of them and stops at the next."""
    tris = planes(np.arange(1, 71) * 0.1)
    tr = Tracer(tris, threads=1, opacity=lambda prim, bary, wo: np.zeros(len(prim), np.float32))
    o, d = up_rays(50)
    h = tr.intersect(o, d)
    np.testing.assert_array_equal(h.prim // 2, MAX_ALPHA_LAYERS - 1)
    assert tr.occluded(o, d, np.full(len(o), np.inf, np.float32)).all()


def cutout_scene(alpha_pixels=(0.0, 0.5, 1.0)):
    """A white floor (z = 0, 8 x 8), a black cut-out plane at z = 1 over x in [-1.5, 1.5] whose Alpha is
    an image of three columns (Closest: x < -0.5, -0.5 .. 0.5, > 0.5), a point light at (0, 0, 2)."""
    sc = SceneModel()
    floor = sc.materials.add("floor", base_color=(1, 1, 1), specular=0.0)
    leaf = sc.materials.add("leaf", base_color=(0, 0, 0), specular=0.0)
    sc.add_mesh(quad((0, 0, 0), (4, 0, 0), (0, 4, 0)), floor, name="Floor")
    tris = quad((0, 0, 1), (1.5, 0, 0), (0, 1.5, 0))
    sc.add_mesh(tris, leaf, name="Leaf", attributes={"uv:UVMap": (tris[:, :, :2] + 1.5) / 3})
    px = np.array([[1, 1, 1, a] for a in alpha_pixels], np.float32).reshape(-1)
    sc.images = [ImageTexture.from_pixels("alpha", px, len(alpha_pixels), 1, is_float=True, srgb=False)]
    nodes = [Node("TEX_IMAGE", {}, {"image": 0, "uv": "uv:UVMap", "interpolation": "Closest", "extension": "EXTEND"}),
             Node("BSDF_PRINCIPLED", {"Base Color": (0, 0, 0, 1), "Alpha": Link(0, "Alpha"), "Specular IOR Level": 0.0})]
    sc.material_graphs = {leaf: ShaderGraph("leaf", nodes, Link(1, "BSDF"))}
    sc.lights.add(POINT, position=(0, 0, 2), power=(100,) * 3, radius=0.0)
    return sc


def test_shadow_rays_through_a_cutout():
    """Floor points whose shadow ray crosses the plane where alpha = 0.5 get half the direct light in
    expectation; where alpha = 0 all of it, where alpha = 1 none."""
    ctx = build(cutout_scene())
    assert ctx.shading.has_cutouts and ctx.shading.cutout.tolist() == [False, False, True, True]
    sc_open = cutout_scene()
    sc_open.triangles, sc_open.normals = sc_open.triangles[:2], sc_open.normals[:2]
    sc_open.material_index, sc_open.object_index = sc_open.material_index[:2], sc_open.object_index[:2]
    sc_open.attributes = {k: v[:2] for k, v in sc_open.attributes.items()}
    open_ctx = build(sc_open)
    rng = np.random.default_rng(1)
    # the shadow ray from (x, y, 0) to the light crosses z = 1 at (x / 2, y / 2): pick the crossings
    for lo, hi, alpha in ((-1.4, -0.6, 0.0), (-0.4, 0.4, 0.5), (0.6, 1.4, 1.0)):
        n = 4000 if alpha == 0.5 else 400
        p = np.column_stack([2 * rng.uniform(lo, hi, n), 2 * rng.uniform(-1.4, 1.4, n), np.zeros(n)])
        got = direct_light(ctx, surface_below(ctx, p), np.random.default_rng(0))[:, 0]
        full = direct_light(open_ctx, surface_below(open_ctx, p), np.random.default_rng(0))[:, 0]
        assert (full > 0).all()
        ratio = got / full
        if alpha == 0.5:
            assert set(np.round(ratio, 5)) <= {0.0, 1.0}  # each ray passes or stops
            mc_close(ratio, 0.5)
        else:
            np.testing.assert_allclose(ratio, 1.0 - alpha, rtol=1e-6)
    assert ctx.shading.messages == []


def test_camera_rays_through_a_constant_alpha_plane():
    """A black plane of Alpha 0.5 (a constant material, no graph) before an emitter: half the camera
    rays reach it, so the image is Le / 2 in expectation; Alpha 0 shows the emitter whole, 1 hides it."""
    le = 2.0
    for alpha in (0.5, 0.0, 1.0):
        sc = SceneModel()
        veil = sc.materials.add("veil", base_color=(0, 0, 0), specular=0.0, alpha=alpha)
        lamp = sc.materials.add("lamp", base_color=(0, 0, 0), emission=(le,) * 3, specular=0.0)
        sc.add_mesh(quad((0, 0, 1), (3, 0, 0), (0, 3, 0)), veil, name="Veil")
        sc.add_mesh(quad((0, 0, 0), (3, 0, 0), (0, 3, 0)), lamp, name="Lamp")
        ctx = build(sc)
        assert (ctx.shading is not None) == (alpha < 1)
        cam = Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), width=16, height=16, ortho_scale=2.0)
        res = render_image(ctx, cam, RenderSettings(pixel_samples=16, gather_m=1, gather_n=1, light_samples=1,
                                                    seed=2, threads=1))
        img = res.combined[..., 0]
        if alpha == 0.5:
            mc_close(img.ravel() / le, 0.5)
            assert 0 < img.min() and img.max() < le  # pixels mix passes and stops
        else:
            np.testing.assert_allclose(img, le * (1 - alpha), rtol=1e-5, atol=1e-6)


def test_constant_alpha_is_in_the_fingerprint():
    from ilv_engine.scene import fingerprint

    a, b = SceneModel(), SceneModel()
    a.materials.add("m")
    b.materials.add("m", alpha=0.5)
    assert fingerprint(a) != fingerprint(b)
