"""Per-point shading of node graphs (textures/closures.py, textures/shading.py): a textured render,
the Mix / Add Shader rule, Normal Map and Bump, a broken graph, and the paper's scenes untouched."""
import numpy as np
import pytest

from core_util import box, build, quad, surface_below
from ilv_engine import materials as bsdf
from ilv_engine.camera import generate_rays
from ilv_engine.integrator import render_image, surface_at
from ilv_engine.scene import Camera, SceneModel
from ilv_engine.settings import RenderSettings
from ilv_engine.textures import closures, graph
from ilv_engine.textures.graph import Link, Node, ShaderGraph
from ilv_engine.textures.images import ImageTexture
from ilv_engine.tracer import Tracer

UV = "uv:UVMap"
A, B = (0.9, 0.5, 0.1), (0.1, 0.3, 0.7)


def floor_scene(nodes, surface, base_color=(0.5, 0.5, 0.5), tangent_sign=None, images=()):
    """A 2 x 2 floor at z = 0 (normal +Z) with UV = ((x + 1) / 2, (y + 1) / 2) and, when
    ``tangent_sign`` is given, the tangent +X with that bitangent sign; its material has the graph."""
    sc = SceneModel()
    m = sc.materials.add("floor", base_color=base_color, specular=0.0)
    tris = quad((0, 0, 0), (1, 0, 0), (0, 1, 0))
    attributes = {UV: (tris[:, :, :2] + 1) / 2}
    if tangent_sign is not None:
        attributes["tangent:UVMap"] = np.broadcast_to(np.array([1.0, 0, 0, tangent_sign]), (2, 3, 4))
    sc.add_mesh(tris, m, attributes=attributes)
    sc.images = list(images)
    sc.material_graphs = {m: ShaderGraph("floor", nodes, surface)}
    return sc


def points(n=64, seed=0, margin=0.9):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-margin, margin, (n, 2)), np.zeros(n)])


def test_closures_register_their_sockets():
    """The closure rows of graph.SUPPORTED carry Blender's socket identifiers."""
    assert "Specular IOR Level" in graph.SUPPORTED["BSDF_PRINCIPLED"][0]
    assert graph.SUPPORTED["MIX_SHADER"] == (("Fac", "Shader", "Shader_001"), ("Shader",))
    assert graph.SUPPORTED["EMISSION"][1] == ("Emission",)
    assert graph.SUPPORTED["BUMP"][0] == ("Strength", "Distance", "Filter Width", "Height", "Normal")
    assert "NORMAL_MAP" in graph.EVALUATORS and "BUMP" in graph.EVALUATORS


def test_checker_base_color_render():
    """An Image Texture (2 x 2 float checker, Closest) on Base Color under a uniform white world:
    every gather ray escapes with weight kd, so each pixel is exactly the albedo at its texel."""
    px = np.array([B + (1,), A + (1,), A + (1,), B + (1,)], np.float32).reshape(-1)  # row 0 = bottom
    img = ImageTexture.from_pixels("checker", px, 2, 2, is_float=True, srgb=False)
    nodes = [Node("TEX_IMAGE", {}, {"image": 0, "uv": UV, "interpolation": "Closest", "extension": "REPEAT"}),
             Node("BSDF_PRINCIPLED", {"Base Color": Link(0, "Color"), "Specular IOR Level": 0.0})]
    sc = floor_scene(nodes, Link(1, "BSDF"), images=[img])
    sc.world = np.ones(3, np.float32)
    ctx = build(sc)
    assert ctx.shading is not None and not ctx.shading.has_cutouts
    cam = Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), width=16, height=16, ortho_scale=2.0)
    res = render_image(ctx, cam, RenderSettings(pixel_samples=4, gather_m=4, gather_n=8, light_samples=1, seed=0,
                                                threads=1))
    # the texel under each pixel centre and under its filter's reach (1.5 px wide): keep the pixels
    # whose whole footprint lies in one texel
    py, px_ = np.mgrid[0:16, 0:16]
    cells = []
    for dx, dy in ((0.5, 0.5), (-0.5, -0.5), (1.5, 1.5), (-0.5, 1.5), (1.5, -0.5)):
        o, d = generate_rays(cam, (px_ + dx).ravel(), (py + dy).ravel())
        xy = o[:, :2] - d[:, :2] * (o[:, 2:] / d[:, 2:])
        cells.append((np.floor((xy[:, 0] + 1)) + 2 * np.floor(xy[:, 1] + 1)).astype(int))
    inside = np.all([c == cells[0] for c in cells], axis=0) & (px_.ravel() > 0) & (px_.ravel() < 15) \
        & (py.ravel() > 0) & (py.ravel() < 15)
    expected = np.array([B, A, A, B])[np.clip(cells[0], 0, 3)]
    got = res.combined.reshape(-1, 3)
    assert inside.sum() >= 100
    np.testing.assert_allclose(got[inside], expected[inside], rtol=1e-4)
    assert {tuple(e) for e in expected[inside]} == {A, B}  # both colours are seen
    assert ctx.shading.messages == []


def test_mix_shader_weights_the_lobes():
    """Mix Shader (Fac = u of the UV map) of Diffuse and Glossy: kd and f0 linear in Fac, the GGX
    alpha the glossy one's; at wi = wo (Schlick's Fresnel is then exactly F0) the BSDF is the
    Fac-weighted sum of the two BSDFs."""
    cd, cg, rough = (0.8, 0.2, 0.1), (0.9, 0.9, 0.6), 0.3
    nodes = [Node("UVMAP", {}, {"uv": UV}), Node("SEPXYZ", {"Vector": Link(0, "UV")}),
             Node("BSDF_DIFFUSE", {"Color": cd + (1,)}), Node("BSDF_GLOSSY", {"Color": cg + (1,), "Roughness": rough}),
             Node("MIX_SHADER", {"Fac": Link(1, "X"), "Shader": Link(2, "BSDF"), "Shader_001": Link(3, "BSDF")})]
    ctx = build(floor_scene(nodes, Link(4, "Shader")))
    p = points()
    s = surface_below(ctx, p)
    table, rows = s.lobes(ctx.materials)
    assert table is s.bsdf and len(table.kd) == len(ctx.materials.kd) + len(p)
    f = ((p[:, 0] + 1) / 2)[:, None]
    np.testing.assert_allclose(table.kd[rows], (1 - f) * np.array(cd), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(table.f0[rows], f * np.array(cg), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(table.alpha[rows], rough ** 2, rtol=1e-6)
    assert table.spec_on[rows].all() and not table.delta[rows].any()
    np.testing.assert_array_equal(table.opacity[rows], 1.0)
    # each closure alone, through the same evaluation
    diffuse = bsdf.MaterialTable.from_lobes(np.tile(cd, (1, 1)), np.zeros((1, 3)), np.ones(1), np.zeros(1, bool),
                                            np.zeros(1, bool), np.ones(1), np.zeros((1, 3)), np.zeros((1, 3)), np.ones(1))
    glossy = bsdf.MaterialTable.from_lobes(np.zeros((1, 3)), np.tile(cg, (1, 1)), np.full(1, rough ** 2),
                                           np.zeros(1, bool), np.zeros(1, bool), np.ones(1), np.zeros((1, 3)),
                                           np.zeros((1, 3)), np.ones(1))
    n = s.ns
    for theta in (0.0, 0.4, 1.0):
        w = np.tile([np.sin(theta), 0.0, np.cos(theta)], (len(p), 1)).astype(np.float32)
        zero = np.zeros(len(p), np.int64)
        mixed = bsdf.evaluate(table, rows, n, w, w)
        expected = (1 - f) * bsdf.evaluate(diffuse, zero, n, w, w) + f * bsdf.evaluate(glossy, zero, n, w, w)
        np.testing.assert_allclose(mixed, expected, rtol=2e-5, atol=1e-7)


def _leaf_table(nodes, surface):
    """The per-point rows at 8 floor points, hit by a tracer without the alpha test (a cut-out
    floor would let surface_below's rays through)."""
    ctx = build(floor_scene(nodes, surface))
    o = (points(8) + [0, 0, 0.01]).astype(np.float32)
    d = np.tile(np.array([0, 0, -1], np.float32), (len(o), 1))
    hits = Tracer(ctx.scene.triangles).intersect(o, d)
    assert hits.hit.all()
    s = surface_at(ctx, o, d, hits)
    table, rows = s.lobes(ctx.materials)
    return ctx, table, rows


@pytest.mark.parametrize("fac, glass", [(0.3, False), (0.7, True)])
def test_mix_glass_where_its_weight_exceeds_half(fac, glass):
    nodes = [Node("BSDF_DIFFUSE", {"Color": (0.5, 0.5, 0.5, 1)}), Node("BSDF_GLASS", {"Color": (1, 1, 1, 1), "IOR": 1.33}),
             Node("MIX_SHADER", {"Fac": fac, "Shader": Link(0, "BSDF"), "Shader_001": Link(1, "BSDF")})]
    _, table, rows = _leaf_table(nodes, Link(2, "Shader"))
    assert (table.glass[rows] == glass).all()
    if glass:
        np.testing.assert_allclose(table.ior[rows], 1.33, rtol=1e-6)
        np.testing.assert_allclose(table.tint[rows], 1.0)
    np.testing.assert_allclose(table.kd[rows], (1 - fac) * 0.5, rtol=1e-5)


def test_transparent_mix_sets_opacity_and_normalizes_the_rest():
    """Mix(Transparent, Diffuse, 0.25): opacity 0.25, the kept hit shades with the full diffuse
    albedo; Principled Alpha multiplies in; Add Shader sums emission."""
    nodes = [Node("BSDF_TRANSPARENT", {"Color": (1, 1, 1, 1)}), Node("BSDF_DIFFUSE", {"Color": (0.6, 0.4, 0.2, 1)}),
             Node("MIX_SHADER", {"Fac": 0.25, "Shader": Link(0, "BSDF"), "Shader_001": Link(1, "BSDF")})]
    ctx, table, rows = _leaf_table(nodes, Link(2, "Shader"))
    assert ctx.shading.has_cutouts and ctx.tracer._opacity is not None
    np.testing.assert_allclose(table.opacity[rows], 0.25, rtol=1e-6)
    np.testing.assert_allclose(table.kd[rows], np.tile([0.6, 0.4, 0.2], (len(rows), 1)), rtol=1e-5)
    nodes = [Node("BSDF_TRANSPARENT", {"Color": (1, 1, 1, 1)}),
             Node("BSDF_PRINCIPLED", {"Base Color": (0.5, 0.5, 0.5, 1), "Alpha": 0.5, "Specular IOR Level": 0.0}),
             Node("MIX_SHADER", {"Fac": 0.5, "Shader": Link(0, "BSDF"), "Shader_001": Link(1, "BSDF")})]
    _, table, rows = _leaf_table(nodes, Link(2, "Shader"))
    np.testing.assert_allclose(table.opacity[rows], 0.25, rtol=1e-6)  # (1 - transparent weight) x Alpha
    np.testing.assert_allclose(table.kd[rows], 0.5, rtol=1e-5)
    nodes = [Node("EMISSION", {"Color": (1, 0.5, 0.25, 1), "Strength": 2.0}), Node("EMISSION", {"Color": (1, 1, 1, 1)}),
             Node("ADD_SHADER", {"Shader": Link(0, "Emission"), "Shader_001": Link(1, "Emission")})]
    _, table, rows = _leaf_table(nodes, Link(2, "Shader"))
    np.testing.assert_allclose(table.emission[rows], np.tile([3.0, 2.0, 1.5], (len(rows), 1)), rtol=1e-6)
    assert not table.spec_on[rows].any() and (table.kd[rows] == 0).all()


def test_single_principled_matches_the_constant_reduction():
    """A graph of one Principled BSDF with constant inputs gives exactly the constant material's row."""
    values = dict(base_color=(0.7, 0.3, 0.2), roughness=0.35, metallic=0.25, specular=0.6, transmission=0.0, ior=1.4)
    nodes = [Node("BSDF_PRINCIPLED", {"Base Color": values["base_color"] + (1,), "Roughness": values["roughness"],
                                      "Metallic": values["metallic"], "Specular IOR Level": values["specular"],
                                      "IOR": values["ior"]})]
    sc = floor_scene(nodes, Link(0, "BSDF"))
    ref = sc.materials.add("constant", **values)
    ctx = build(sc)
    s = surface_below(ctx, points(4))
    table, rows = s.lobes(ctx.materials)
    for f in ("kd", "f0", "alpha", "p_spec", "spec_on", "glass", "mirror", "tint", "emission", "opacity"):
        np.testing.assert_array_equal(getattr(table, f)[rows], np.repeat(getattr(ctx.materials, f)[ref:ref + 1], 4, 0),
                                      err_msg=f)


# -- Normal Map and Bump ------------------------------------------------------------------------------
def _normal_graph(color, strength=1.0):
    return [Node("NORMAL_MAP", {"Color": tuple(color) + (1.0,), "Strength": strength}, {"uv": UV, "space": "TANGENT"}),
            Node("BSDF_PRINCIPLED", {"Normal": Link(0, "Normal")})]


def _ns(sc, below=False):
    ctx = build(sc)
    p = points(16)
    if not below:
        return ctx, surface_below(ctx, p).ns
    o = (p - [0, 0, 0.01]).astype(np.float32)
    d = np.tile(np.array([0, 0, 1], np.float32), (len(p), 1))
    s = surface_at(ctx, o, d, ctx.tracer.intersect(o, d))
    np.testing.assert_allclose(s.ng, np.tile([0, 0, -1], (len(p), 1)))
    return ctx, s.ns


def test_flat_normal_map_leaves_the_normal():
    ctx, ns = _ns(floor_scene(_normal_graph((0.5, 0.5, 1.0)), Link(1, "BSDF"), tangent_sign=1.0))
    np.testing.assert_allclose(ns, np.tile([0, 0, 1.0], (len(ns), 1)), atol=1e-6)
    assert ctx.shading.messages == []


@pytest.mark.parametrize("axis, sign, strength, below", [(0, 1.0, 1.0, False), (1, 1.0, 1.0, False),
                                                         (1, -1.0, 1.0, False), (0, 1.0, 0.5, False),
                                                         (0, 1.0, 1.0, True)])
def test_tilted_normal_map(axis, sign, strength, below):
    """Tangent-space (sin t, 0, cos t) tilts toward the tangent (+X), (0, sin t, cos t) toward
    sign x (N x T) = sign x (+Y); Strength blends from the shading normal; a back face sees the
    whole normal flipped (Cycles)."""
    t = 0.5
    c = [0.5, 0.5, 0.5 + 0.5 * np.cos(t)]
    c[axis] += 0.5 * np.sin(t)
    _, ns = _ns(floor_scene(_normal_graph(c, strength), Link(1, "BSDF"), tangent_sign=sign), below)
    full = np.zeros(3)
    full[axis], full[2] = np.sin(t) * (sign if axis == 1 else 1.0), np.cos(t)
    up = np.array([0, 0, 1.0])
    expected = up + (full - up) * strength
    expected /= np.linalg.norm(expected)
    if below:
        expected = -expected
    np.testing.assert_allclose(ns, np.tile(expected, (len(ns), 1)), atol=2e-6)


def test_normal_map_without_tangents_falls_back():
    sc = floor_scene(_normal_graph((0.9, 0.5, 0.7)), Link(1, "BSDF"))  # no tangent attribute
    ctx, ns = _ns(sc)
    np.testing.assert_allclose(ns, np.tile([0, 0, 1.0], (len(ns), 1)), atol=1e-6)
    surface_below(ctx, points(4, seed=3))
    assert len(ctx.shading.messages) == 1 and "tangents" in ctx.shading.messages[0]


@pytest.mark.parametrize("invert, strength", [(False, 1.0), (True, 1.0), (False, 0.0), (False, 0.5)])
def test_bump_of_a_ramp(invert, strength):
    """Height = u = (x + 1) / 2, Distance 0.1: the surface gradient is (0.05, 0, 0), so the normal
    is normalize(-0.05, 0, 1) (Invert: +0.05), blended with +Z by Strength."""
    nodes = [Node("UVMAP", {}, {"uv": UV}), Node("SEPXYZ", {"Vector": Link(0, "UV")}),
             Node("BUMP", {"Height": Link(1, "X"), "Distance": 0.1, "Strength": strength}, {"invert": invert}),
             Node("BSDF_PRINCIPLED", {"Normal": Link(2, "Normal")})]
    _, ns = _ns(floor_scene(nodes, Link(3, "BSDF")))
    bent = np.array([0.05 if invert else -0.05, 0.0, 1.0])
    bent /= np.linalg.norm(bent)
    expected = strength * bent + (1 - strength) * np.array([0, 0, 1.0])
    expected /= np.linalg.norm(expected)
    np.testing.assert_allclose(ns, np.tile(expected, (len(ns), 1)), atol=1e-4)


def test_bump_matches_the_height_slope_off_axis():
    """A height sloping along the diagonal (u + v) bends the normal against the diagonal, whatever
    the triangle's edge directions (both triangles of the quad)."""
    nodes = [Node("UVMAP", {}, {"uv": UV}), Node("SEPXYZ", {"Vector": Link(0, "UV")}),
             Node("MATH", {"Value": Link(1, "X"), "Value_001": Link(1, "Y")}, {"operation": "ADD"}),
             Node("BUMP", {"Height": Link(2, "Value"), "Distance": 0.1}),
             Node("BSDF_DIFFUSE", {"Normal": Link(3, "Normal")})]
    _, ns = _ns(floor_scene(nodes, Link(4, "BSDF")))
    expected = np.array([-0.05, -0.05, 1.0]) / np.linalg.norm([-0.05, -0.05, 1.0])
    np.testing.assert_allclose(ns, np.tile(expected, (len(ns), 1)), atol=1e-4)


# -- failures and the paper's scenes -------------------------------------------------------------------
def test_broken_graph_keeps_the_constant_row():
    nodes = [Node("TEX_NOISE", {}, {}, "Noise Texture"), Node("BSDF_PRINCIPLED", {"Base Color": Link(0, "Color")})]
    ctx = build(floor_scene(nodes, Link(1, "BSDF"), base_color=(0.3, 0.6, 0.9)))
    for seed in (0, 1):
        s = surface_below(ctx, points(8, seed=seed))
        table, rows = s.lobes(ctx.materials)
        assert s.bsdf is None and table is ctx.materials
        np.testing.assert_allclose(table.kd[rows], np.tile([0.3, 0.6, 0.9], (8, 1)), rtol=1e-6)
    assert len(ctx.shading.messages) == 1
    assert "Noise Texture" in ctx.shading.messages[0] and "constant" in ctx.shading.messages[0]


def _room(extra_graph=False):
    sc = SceneModel()
    wall = sc.materials.add("wall", base_color=(0.7, 0.6, 0.5), roughness=0.4)
    lamp = sc.materials.add("lamp", base_color=(0, 0, 0), emission=(8.0, 8.0, 8.0), specular=0.0)
    sc.add_mesh(box((-1, -1, 0), (1, 1, 2)), wall, name="Room")
    sc.add_mesh(quad((0, 0, 1.98), (0.3, 0, 0), (0, -0.3, 0)), lamp, name="Lamp")
    if extra_graph:  # a graph material no triangle uses: shading is built, no point is textured
        unused = sc.materials.add("unused")
        sc.material_graphs = {unused: ShaderGraph("unused", [Node("BSDF_DIFFUSE")], Link(0, "BSDF"))}
    return sc


def test_paper_like_scene_has_no_shading_and_renders_unchanged():
    """Constant, opaque materials: no Shading, no alpha test; a Shading whose graphs touch no point
    leaves the render bit for bit the same (resolve returns the Surface unchanged)."""
    plain = build(_room())
    assert plain.shading is None and plain.tracer._opacity is None
    with_graph = build(_room(extra_graph=True))
    assert with_graph.shading is not None and not with_graph.shading.has_cutouts
    cam = Camera.look_at((0, -0.9, 1.0), (0, 1, 1.0), fov_deg=70, width=12, height=8)
    st = RenderSettings(pixel_samples=2, gather_m=2, gather_n=4, light_samples=2, seed=4, threads=1)
    a, b = render_image(plain, cam, st), render_image(with_graph, cam, st)
    for c in a.passes:
        np.testing.assert_array_equal(a.passes[c], b.passes[c])
    assert a.combined.max() > 0


def test_may_be_transparent_is_static():
    opaque = ShaderGraph("o", [Node("BSDF_PRINCIPLED", {"Alpha": 1.0})], Link(0, "BSDF"))
    faded = ShaderGraph("f", [Node("BSDF_PRINCIPLED", {"Alpha": 0.5})], Link(0, "BSDF"))
    mixed = ShaderGraph("m", [Node("BSDF_DIFFUSE"), Node("BSDF_TRANSPARENT"),
                              Node("MIX_SHADER", {"Shader": Link(0, "BSDF"), "Shader_001": Link(1, "BSDF")})],
                        Link(2, "Shader"))
    assert not closures.may_be_transparent(opaque)
    assert closures.may_be_transparent(faded) and closures.may_be_transparent(mixed)
