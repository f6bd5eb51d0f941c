"""ShaderGraph construction (validation, loops, digest) and Evaluation (conversions, implicit
inputs, memoization, messages) and the value nodes at hand-checked points. Every node is also
compared with Cycles' own render in tests/blender/test_graph_vs_cycles.py."""
import math

import numpy as np
import pytest

from ilv_engine.textures import graph as G
from ilv_engine.textures import nodes as N
from ilv_engine.textures.graph import Evaluation, GraphError, GraphInputs, Link, Node, ShaderGraph
from ilv_engine.textures.images import ImageTexture


def _inputs(n=4, attributes=None, wo=(0.0, 0.0, 1.0), images=(), backfacing=None):
    up = np.tile(np.float32([0, 0, 1]), (n, 1))
    return GraphInputs(p=np.zeros((n, 3), np.float32), ns=up, ng=up,
                       wo=np.tile(np.float32(wo), (n, 1)), attribute=(attributes or {}).get,
                       images=list(images), backfacing=backfacing)


def _eval(nodes, out, kind, n=4, **kw):
    ev = Evaluation(ShaderGraph("m", nodes), _inputs(n, **kw))
    return ev.value(out, kind), ev


# ---- construction ---------------------------------------------------------------------------------
def test_a_node_loop_raises_graph_error_naming_a_node():
    nodes = [Node("MATH", {"Value": Link(1, "Value")}, name="first"),
             Node("MATH", {"Value": Link(2, "Value")}, name="second"),
             Node("MATH", {"Value": Link(0, "Value")}, name="third")]
    with pytest.raises(GraphError, match=r"node '(first|second|third)' \(MATH\) is part of a node loop"):
        ShaderGraph("looped", nodes)
    with pytest.raises(GraphError, match="loop"):
        ShaderGraph("self", [Node("INVERT", {"Color": Link(0, "Color")}, name="self")])
    # a diamond (one node read twice) is not a loop
    ShaderGraph("diamond", [Node("VALUE", props={"value": 1.0}),
                            Node("MATH", {"Value": Link(0, "Value")}),
                            Node("MATH", {"Value": Link(0, "Value"), "Value_001": Link(1, "Value")})])


def test_links_must_point_at_existing_nodes_and_outputs():
    with pytest.raises(GraphError, match="lacks"):
        ShaderGraph("m", [Node("MATH", {"Value": Link(3, "Value")})])
    with pytest.raises(GraphError, match="does not output"):
        ShaderGraph("m", [Node("VALUE"), Node("MATH", {"Value": Link(0, "Colour")})])
    with pytest.raises(GraphError, match="has no input 'Vector'"):
        ShaderGraph("m", [Node("MATH", {"Vector": 1.0})])
    with pytest.raises(GraphError, match="Surface"):
        ShaderGraph("m", [Node("VALUE")], surface=Link(1, "BSDF"))


def test_digest_is_equal_for_equal_graphs_and_changes_with_any_value():
    def build(value=0.25, op="MULTIPLY", socket="X", name="a", uv="uv:UVMap"):
        return ShaderGraph(name, [Node("UVMAP", {}, {"uv": uv}, name=name + "uv"),
                                  Node("SEPXYZ", {"Vector": Link(0, "UV")}),
                                  Node("MATH", {"Value": Link(1, socket), "Value_001": value},
                                       {"operation": op, "use_clamp": False})])
    base = build().digest()
    assert build(np.float32(0.25), name="other").digest() == base  # names and float types do not count
    assert build(0.5).digest() != base
    assert build(op="ADD").digest() != base
    assert build(socket="Y").digest() != base
    assert build(uv="uv:Other").digest() != base
    ramp = {"interpolation": "LINEAR", "color_mode": "RGB", "positions": [0.0, 1.0],
            "colors": [(0, 0, 0, 1), (1, 1, 1, 1)]}
    a = ShaderGraph("r", [Node("VALTORGB", {"Fac": 0.5}, {"ramp": ramp})])
    b = ShaderGraph("r", [Node("VALTORGB", {"Fac": 0.5}, {"ramp": dict(ramp, colors=[[0, 0, 0, 1], [1, 1, 1, 1]])})])
    c = ShaderGraph("r", [Node("VALTORGB", {"Fac": 0.5}, {"ramp": dict(ramp, positions=[0.0, 0.9])})])
    assert a.digest() == b.digest() != c.digest()


# ---- evaluation: conversions, implicit inputs, memoization --------------------------------------------
def test_implicit_conversions_follow_cycles():
    rgb = Node("RGB", props={"color": (0.2, 0.5, 0.9, 1.0)})
    xyz = Node("COMBXYZ", {"X": 0.3, "Y": 0.6, "Z": 1.2})
    val = Node("VALUE", props={"value": 0.7})
    ev = Evaluation(ShaderGraph("m", [rgb, xyz, val]), _inputs(3))
    assert np.allclose(ev.value(Link(0, "Color"), "float"), 0.2126 * 0.2 + 0.7152 * 0.5 + 0.0722 * 0.9)
    assert np.allclose(ev.value(Link(1, "Vector"), "float"), 0.7)
    assert np.allclose(ev.value(Link(1, "Vector"), "color"), [0.3, 0.6, 1.2])
    assert np.allclose(ev.value(Link(2, "Value"), "color"), 0.7) and ev.value(Link(2, "Value"), "vector").shape == (3, 3)
    assert np.allclose(ev.value((0.2, 0.5, 0.9, 0.1), "float"), 0.2126 * 0.2 + 0.7152 * 0.5 + 0.0722 * 0.9)
    assert np.allclose(ev.value((0.3, 0.6, 1.2), "float"), 0.7)  # a 3-tuple is a vector
    assert ev.value(0.5, "float").dtype == np.float32 and ev.value(None, "color").shape == (3, 3)
    with pytest.raises(ValueError):
        ev.value(0.5, "colour")


def test_absent_inputs_take_their_implicit_values():
    gen = np.float32([[0.1, 0.2, 0.3], [0.5, 0.5, 0.5]])
    nodes = [Node("TEX_CHECKER", {"Scale": 1.0, "Color1": (1, 1, 1, 1), "Color2": (0, 0, 0, 1)}),
             Node("FRESNEL", {"IOR": 1.5})]
    ev = Evaluation(ShaderGraph("m", nodes), _inputs(2, {"generated": gen}))
    # floor of (p + 1e-6) * 0.999999 is 0 for every axis at these points: (0 == 0) == 0 is false
    assert np.allclose(ev.value(Link(0, "Fac"), "float"), 0.0)
    assert np.allclose(ev.input(1, "Normal", "vector"), [0, 0, 1])  # inputs.ns
    assert np.allclose(ev.value(Link(1, "Fac"), "float"), 0.04)      # normal incidence, IOR 1.5
    assert not ev.messages


def test_a_missing_attribute_gives_zeros_and_one_message():
    nodes = [Node("UVMAP", props={"uv": "uv:Gone"}, name="UV Map"), Node("SEPXYZ", {"Vector": Link(0, "UV")}),
             Node("MATH", {"Value": Link(1, "X"), "Value_001": Link(1, "Y")})]
    ev = Evaluation(ShaderGraph("Wood", nodes), _inputs(3))
    assert np.allclose(ev.value(Link(2, "Value"), "float"), 0.0)
    assert np.allclose(ev.value(Link(0, "UV"), "vector"), 0.0)
    assert ev.messages == ["Material 'Wood': node 'UV Map' (UVMAP): reads attribute 'uv:Gone' that the mesh lacks; using zeros"]


def test_each_node_is_evaluated_once_per_evaluation(monkeypatch):
    calls = []

    def counted(ev, i, node):
        calls.append(i)
        return {"Value": ("float", np.full(ev.n, 2.0, np.float32))}
    monkeypatch.setitem(G.SUPPORTED, "TEST_COUNTED", ((), ("Value",)))
    monkeypatch.setitem(G.EVALUATORS, "TEST_COUNTED", counted)
    nodes = [Node("TEST_COUNTED"), Node("MATH", {"Value": Link(0, "Value"), "Value_001": Link(0, "Value")}),
             Node("MATH", {"Value": Link(0, "Value"), "Value_001": Link(1, "Value")})]
    ev = Evaluation(ShaderGraph("m", nodes), _inputs(5))
    assert np.allclose(ev.value(Link(2, "Value"), "float"), 6.0)
    ev.value(Link(1, "Value"), "float")
    assert calls == [0]


def test_register_adds_sockets_and_an_optional_evaluator(monkeypatch):
    monkeypatch.setattr(G, "SUPPORTED", dict(G.SUPPORTED))
    monkeypatch.setattr(G, "EVALUATORS", dict(G.EVALUATORS))
    G.register("TEST_CLOSURE", ("Color", "Normal"), ("BSDF",))
    G.register("TEST_NORMAL", ("Strength",), ("Normal",),
               lambda ev, i, node: {"Normal": ("vector", ev.input(i, "Strength", "vector", 1.0))})
    assert G.SUPPORTED["TEST_CLOSURE"] == (("Color", "Normal"), ("BSDF",))
    nodes = [Node("TEST_NORMAL", {"Strength": 0.5}), Node("TEST_CLOSURE", {"Normal": Link(0, "Normal")}),
             Node("TEX_NOISE")]
    ev = Evaluation(ShaderGraph("m", nodes, surface=Link(1, "BSDF")), _inputs(2))
    assert np.allclose(ev.input(1, "Normal", "vector"), 0.5)
    assert np.allclose(ev.input(1, "Color", "color", (0.1, 0.2, 0.3, 1.0)), [0.1, 0.2, 0.3])
    with pytest.raises(GraphError, match="closure"):
        ev.value(Link(1, "BSDF"), "color")
    with pytest.raises(GraphError, match=r"TEX_NOISE\) is not supported"):
        ev.value(Link(2, "Color"), "color")


# ---- value nodes at hand-checked points ----------------------------------------------------------------
def _math(op, a, b, c=0.0):
    """Node MATH with operation ``op`` at len(a) points whose inputs are a, b, c."""
    n = len(a)
    attrs = {"a": np.stack([np.float32(a), np.float32(b), np.broadcast_to(np.float32(c), n)], 1)}
    nodes = [Node("TEX_COORD", props={"uv": "a"}), Node("SEPXYZ", {"Vector": Link(0, "UV")}),
             Node("MATH", {"Value": Link(1, "X"), "Value_001": Link(1, "Y"), "Value_002": Link(1, "Z")},
                  {"operation": op})]
    return _eval(nodes, Link(2, "Value"), "float", n=n, attributes=attrs)[0]


@pytest.mark.parametrize("op, a, b, c, want", [
    ("DIVIDE", [1, 3], [0, 2], 0, [0, 1.5]),
    ("POWER", [-2, -2, 2], [3, 0.5, 0.5], 0, [-8, 0, math.sqrt(2)]),
    ("LOGARITHM", [8, -1, 8], [2, 2, 1], 0, [3, 0, 0]),
    ("SQRT", [-4, 9], [0, 0], 0, [0, 3]),
    ("INVERSE_SQRT", [0, 4], [0, 0], 0, [0, 0.5]),
    ("MODULO", [-5.5, 5.5], [2, 0], 0, [-1.5, 0]),
    ("FLOORED_MODULO", [-5.5, 5.5], [2, 0], 0, [0.5, 0]),
    ("WRAP", [5.5, -0.5], [2, 2], [0, 0], [1.5, 1.5]),
    ("SNAP", [5.5, 5.5], [2, 0], 0, [4, 0]),
    ("PINGPONG", [2.5, 3.5], [2, 0], 0, [1.5, 0]),
    ("COMPARE", [1.0, 1.0], [1.05, 1.2], [0.1, 0.1], [1, 0]),
    ("SMOOTH_MIN", [1.0, 1.0], [1.0, 3.0], [0.0, 1.0], [1.0, 1.0]),
    ("SMOOTH_MIN", [1.0], [1.0], [1.0], [1.0 - 1.0 / 6.0]),
    ("SMOOTH_MAX", [1.0], [1.0], [1.0], [1.0 + 1.0 / 6.0]),
    ("SIGN", [-3, 0, 2], [0, 0, 0], 0, [-1, 0, 1]),
    ("TRUNC", [-1.5, 1.5], [0, 0], 0, [-1, 1]),
    ("ROUND", [-1.5, 1.5], [0, 0], 0, [-1, 2]),
    ("ARCSINE", [2.0, 0.5], [0, 0], 0, [math.pi / 2, math.asin(0.5)]),
    ("ARCTAN2", [0.0, 1.0], [0.0, 0.0], 0, [0.0, math.pi / 2]),
    ("MULTIPLY_ADD", [2], [3], [4], [10]),
])
def test_math_operations_are_cycles_safe_forms(op, a, b, c, want):
    got = _math(op, a, b, c)
    assert np.allclose(got, want, atol=1e-6), (op, got)


def test_math_node_reads_its_inputs_and_clamps():
    node = Node("MATH", {"Value": 0.75, "Value_001": 2.0}, {"operation": "MULTIPLY", "use_clamp": True})
    got, _ = _eval([node], Link(0, "Value"), "float")
    assert np.allclose(got, 1.0)
    node = Node("MATH", {"Value": 0.75}, {"operation": "MULTIPLY_ADD"})  # absent inputs: Blender's 0.5
    assert np.allclose(_eval([node], Link(0, "Value"), "float")[0], 0.75 * 0.5 + 0.5)
    assert len(N.MATH) == 41  # every operation of ShaderNodeMath (Blender 4.2-5.0)


def test_hsv_and_hsl_conversions():
    rgb = np.float32([[1, 0, 0], [0.5, 0.25, 0], [0.2, 0.2, 0.2], [0.1, 0.6, 0.9], [0, 0, 0]])
    hsv = N.rgb_to_hsv(rgb)
    assert np.allclose(hsv[:3], [[0, 1, 1], [1 / 12, 1, 0.5], [0, 0, 0.2]], atol=1e-6)
    assert np.allclose(N.hsv_to_rgb(hsv), rgb, atol=1e-6)
    assert np.allclose(N.hsl_to_rgb(N.rgb_to_hsl(rgb)), rgb, atol=1e-6)
    assert np.allclose(N.rgb_to_hsl(rgb[:2]), [[0, 1, 0.5], [1 / 12, 1, 0.25]], atol=1e-6)


def test_mix_blends_at_known_values():
    a, b = np.float32([[0.2, 0.6, 0.9]]), np.float32([[0.5, 0.0, 0.8]])
    t1 = np.float32([1.0])

    def blend(mode, t=t1):
        return N.blend(None, 0, mode, t, a, b)
    assert np.allclose(blend("MULTIPLY"), a * b)
    assert np.allclose(blend("SCREEN"), 1 - (1 - a) * (1 - b))
    assert np.allclose(blend("DIVIDE"), [[0.4, 0.6, 1.125]])  # the zero channel keeps A
    assert np.allclose(blend("EXCLUSION"), np.maximum(a + b - 2 * a * b, 0))
    assert np.allclose(blend("LINEAR_LIGHT"), a + 2 * b - 1)
    assert np.allclose(blend("MIX", np.float32([0.25])), 0.75 * a + 0.25 * b)
    assert np.allclose(blend("VALUE"), N.hsv_to_rgb(np.concatenate([N.rgb_to_hsv(a)[:, :2], [[0.8]]], 1)))
    assert set(N.BLENDS) == {"MIX", "DARKEN", "MULTIPLY", "BURN", "LIGHTEN", "SCREEN", "DODGE", "ADD",
                             "OVERLAY", "SOFT_LIGHT", "LINEAR_LIGHT", "DIFFERENCE", "EXCLUSION",
                             "SUBTRACT", "DIVIDE", "HUE", "SATURATION", "VALUE", "COLOR"}


def test_mix_node_factor_and_result_clamps():
    def mix(**props):
        node = Node("MIX", {"Factor_Float": 1.5, "A_Color": (0.5, 0.5, 0.5, 1), "B_Color": (0.9, 0.8, 0.1, 1)},
                    dict(data_type="RGBA", blend_type="ADD", **props))
        return _eval([node], Link(0, "Result_Color"), "color")[0][0]
    assert np.allclose(mix(clamp_factor=True), [1.4, 1.3, 0.6])
    assert np.allclose(mix(clamp_factor=False), [1.85, 1.7, 0.65])
    assert np.allclose(mix(clamp_factor=True, clamp_result=True), [1.0, 1.0, 0.6])
    vec = Node("MIX", {"Factor_Vector": (0.0, 0.5, 2.0), "A_Vector": (1, 1, 1), "B_Vector": (3, 3, 3)},
               {"data_type": "VECTOR", "factor_mode": "NON_UNIFORM", "clamp_factor": False})
    assert np.allclose(_eval([vec], Link(0, "Result_Vector"), "vector")[0], [1, 2, 5])
    legacy = Node("MIX_RGB", {"Fac": 1.5, "Color1": (0.5, 0.5, 0.5, 1), "Color2": (0.9, 0.8, 0.1, 1)},
                  {"blend_type": "ADD", "use_clamp": True})
    assert np.allclose(_eval([legacy], Link(0, "Color"), "color")[0], [1.0, 1.0, 0.6])  # factor always clamped


def test_colorband_interpolations():
    pos, col = [0.2, 0.6], [[1, 0, 0, 1], [0, 0, 1, 0]]
    x = np.float32([0.0, 0.2, 0.4, 0.6, 1.0])
    lin = N.colorband(pos, col, "LINEAR", x)
    assert np.allclose(lin, [[1, 0, 0, 1], [1, 0, 0, 1], [0.5, 0, 0.5, 0.5], [0, 0, 1, 0], [0, 0, 1, 0]], atol=1e-6)
    assert np.allclose(N.colorband(pos, col, "CONSTANT", x)[:, 0], [1, 1, 1, 0, 0])
    assert np.allclose(N.colorband(pos, col, "EASE", np.float32([0.3]))[0, 0], 1 - (3 * 0.25**2 - 2 * 0.25**3), atol=1e-6)
    spline = N.colorband(pos, col, "B_SPLINE", np.linspace(0, 1, 50, dtype=np.float32))
    assert (spline >= 0).all() and (spline <= 1).all() and np.all(np.diff(spline[:, 0]) <= 1e-6)
    # unsorted stops are sorted, as Blender keeps them
    assert np.allclose(N.colorband(pos[::-1], col[::-1], "LINEAR", x), lin)


def test_color_ramp_node_uses_cycles_table_and_alpha():
    ramp = {"interpolation": "LINEAR", "color_mode": "RGB", "positions": [0.0, 1.0],
            "colors": [[0, 0, 0, 1], [1, 0.5, 0.25, 0]]}
    nodes = [Node("VALTORGB", {"Fac": 0.3}, {"ramp": ramp}),
             Node("VALTORGB", {"Fac": 0.3}, {"ramp": dict(ramp, interpolation="CONSTANT")})]
    ev = Evaluation(ShaderGraph("m", nodes), _inputs(1))
    assert np.allclose(ev.value(Link(0, "Color"), "color"), [0.3, 0.15, 0.075], atol=1e-6)
    assert np.allclose(ev.value(Link(0, "Alpha"), "float"), 0.7, atol=1e-6)
    assert np.allclose(ev.value(Link(1, "Color"), "color"), 0.0)
    bad = Node("VALTORGB", {"Fac": 0.3}, {"ramp": dict(ramp, color_mode="HSV")})
    _, ev = _eval([bad], Link(0, "Color"), "color")
    assert ev.messages and "HSV" in ev.messages[0]


def test_checker_mapping_and_vectors():
    uv = np.float32([[0.1, 0.1], [0.3, 0.1], [0.3, 0.3]])
    nodes = [Node("UVMAP", props={"uv": "uv:UVMap"}),
             Node("TEX_CHECKER", {"Vector": Link(0, "UV"), "Scale": 5.0, "Color1": (1, 0, 0, 1), "Color2": (0, 1, 0, 1)})]
    ev = Evaluation(ShaderGraph("m", nodes), _inputs(3, {"uv:UVMap": uv}))
    # cells (0,0,0), (1,0,0), (1,1,0): ((x%2 == y%2) == z%2) -> 0, 1, 0
    assert np.allclose(ev.value(Link(1, "Fac"), "float"), [0, 1, 0])
    assert np.allclose(ev.value(Link(1, "Color"), "color"), [[0, 1, 0], [1, 0, 0], [0, 1, 0]])

    def mapping(kind, v, loc=(1, 2, 3), rot=(0, 0, math.pi / 2), scale=(2, 2, 2)):
        node = Node("MAPPING", {"Vector": tuple(v), "Location": loc, "Rotation": rot, "Scale": scale},
                    {"vector_type": kind})
        return _eval([node], Link(0, "Vector"), "vector", n=1)[0][0]
    assert np.allclose(mapping("POINT", (1, 0, 0)), [1, 4, 3], atol=1e-6)
    assert np.allclose(mapping("TEXTURE", mapping("POINT", (0.3, -0.2, 0.7))), [0.3, -0.2, 0.7], atol=1e-5)
    assert np.allclose(mapping("VECTOR", (1, 0, 0)), [0, 2, 0], atol=1e-6)
    assert np.allclose(mapping("NORMAL", (1, 0, 0)), [0, 1, 0], atol=1e-6)
    r = N.euler_to_matrix(np.float32([[0.3, -0.4, 1.1]]))[0]
    rx, ry, rz = (np.array(m) for m in (
        [[1, 0, 0], [0, math.cos(0.3), -math.sin(0.3)], [0, math.sin(0.3), math.cos(0.3)]],
        [[math.cos(-0.4), 0, math.sin(-0.4)], [0, 1, 0], [-math.sin(-0.4), 0, math.cos(-0.4)]],
        [[math.cos(1.1), -math.sin(1.1), 0], [math.sin(1.1), math.cos(1.1), 0], [0, 0, 1]]))
    assert np.allclose(r, rz @ ry @ rx, atol=1e-6)
    sep = Node("SEPXYZ", {"Vector": (1.0, 2.0, 3.0)})
    assert np.allclose(_eval([sep], Link(0, "Z"), "float")[0], 3.0)


def test_colour_adjustment_nodes():
    c = (0.2, 0.5, 0.8, 1.0)
    inv = _eval([Node("INVERT", {"Fac": 1.0, "Color": c})], Link(0, "Color"), "color")[0][0]
    assert np.allclose(inv, [0.8, 0.5, 0.2])
    gam = _eval([Node("GAMMA", {"Color": (0.25, -0.5, 0.0, 1.0), "Gamma": 2.0})], Link(0, "Color"), "color")[0][0]
    assert np.allclose(gam, [0.0625, -0.5, 0.0])  # only positive channels are raised
    assert np.allclose(_eval([Node("GAMMA", {"Color": c, "Gamma": 0.0})], Link(0, "Color"), "color")[0], 1.0)
    same = _eval([Node("HUE_SAT", {"Hue": 0.5, "Saturation": 1.0, "Value": 1.0, "Fac": 1.0, "Color": c})],
                 Link(0, "Color"), "color")[0][0]
    assert np.allclose(same, c[:3], atol=1e-6)  # hue 0.5 is no shift
    nodes = [Node("SEPARATE_COLOR", {"Color": c}, {"mode": "HSV"}),
             Node("COMBINE_COLOR", {"Red": Link(0, "Red"), "Green": Link(0, "Green"), "Blue": Link(0, "Blue")}, {"mode": "HSV"})]
    assert np.allclose(_eval(nodes, Link(1, "Color"), "color")[0], c[:3], atol=1e-6)


def test_fresnel_and_layer_weight():
    cos = np.float32([1.0, 0.5, 0.1])
    wo = np.stack([np.sqrt(1 - cos**2), np.zeros(3), cos], 1).astype(np.float32)
    ev = Evaluation(ShaderGraph("m", [Node("FRESNEL", {"IOR": 1.5}), Node("LAYER_WEIGHT", {"Blend": 0.5})]),
                    GraphInputs(p=np.zeros((3, 3), np.float32), ns=np.tile(np.float32([0, 0, 1]), (3, 1)),
                                ng=np.tile(np.float32([0, 0, 1]), (3, 1)), wo=wo, attribute={}.get, images=[]))
    f = ev.value(Link(0, "Fac"), "float")
    assert np.isclose(f[0], 0.04) and f[0] < f[1] < f[2] < 1
    assert np.allclose(ev.value(Link(1, "Facing"), "float"), 1 - cos, atol=1e-6)
    assert np.allclose(ev.value(Link(1, "Fresnel"), "float"), N.fresnel_dielectric_cos(cos, np.float32(2.0)), atol=1e-6)
    back = Evaluation(ev.graph, GraphInputs(**{**ev.inputs.__dict__, "backfacing": np.array([False, False, True])}))
    assert back.value(Link(0, "Fac"), "float")[2] == 1.0  # 1/IOR at a grazing angle: total internal reflection


def test_image_texture_alpha_association_and_fallbacks():
    straight = ImageTexture.from_pixels("s", np.float32([0.8, 0.4, 0.2, 0.5]), 1, 1, is_float=False, srgb=False)
    premul = ImageTexture.from_pixels("p", np.float32([0.4, 0.2, 0.1, 0.5]), 1, 1, is_float=True, srgb=False,
                                      premultiplied=True)
    uv = {"uv:UVMap": np.float32([[0.5, 0.5]])}

    def colour(index, alpha_linked, **props):
        nodes = [Node("TEX_IMAGE", {}, dict(image=index, uv="uv:UVMap", interpolation="Closest", **props), name="img")]
        if alpha_linked:
            nodes.append(Node("MATH", {"Value": Link(0, "Alpha")}))
        ev = Evaluation(ShaderGraph("m", nodes), _inputs(1, uv, images=[straight, premul]))
        return ev.value(Link(0, "Color"), "color")[0], ev.value(Link(0, "Alpha"), "float")[0], ev
    code = np.round(np.float32([0.8, 0.4, 0.2]) * 255) / 255
    assert np.allclose(colour(0, False)[0], code * colour(0, False)[1], atol=1e-6)  # associated
    assert np.allclose(colour(0, True)[0], code, atol=1e-6)                        # straight
    assert np.allclose(colour(1, False)[0], [0.4, 0.2, 0.1]) and np.allclose(colour(1, True)[0], [0.8, 0.4, 0.2])
    assert np.allclose(colour(0, False, alpha_mode="CHANNEL_PACKED")[0], code, atol=1e-6)
    assert colour(0, False, alpha_mode="NONE")[1] == 1.0
    pink, _, ev = colour(None, False)
    assert np.allclose(pink, [1, 0, 1]) and "no image" in ev.messages[0]
    means = Evaluation(ShaderGraph("m", [Node("TEX_IMAGE", {}, {"image": 1, "uv": "uv:none"})]),
                       GraphInputs.single([straight, premul]), image_means=True)
    assert np.allclose(means.value(Link(0, "Color"), "color"), premul.mean[:3]) and not means.messages


def test_texture_coordinates_and_constants():
    attrs = {"uv:UVMap": np.float32([[0.25, 0.75]]), "generated": np.float32([[0.1, 0.2, 0.3]])}
    nodes = [Node("TEX_COORD", props={"uv": "uv:UVMap"}), Node("RGB", props={"color": (0.1, 0.2, 0.3, 1.0)}),
             Node("VALUE", props={"value": 4.0}), Node("VALUE")]
    ev = Evaluation(ShaderGraph("m", nodes), _inputs(1, attrs))
    assert np.allclose(ev.value(Link(0, "UV"), "vector"), [0.25, 0.75, 0.0])
    assert np.allclose(ev.value(Link(0, "Generated"), "vector"), [0.1, 0.2, 0.3])
    assert not ev.messages  # Object was never read, so its absence is not reported
    assert np.allclose(ev.value(Link(0, "Camera"), "vector"), 0.0) and "Camera" in ev.messages[-1]
    assert np.allclose(ev.value(Link(1, "Color"), "color"), [0.1, 0.2, 0.3])
    assert np.allclose(ev.value(Link(2, "Value"), "float"), 4.0)
    assert np.allclose(ev.value(Link(3, "Value"), "float"), 0.5) and "'value'" in ev.messages[-1]


def test_every_supported_value_node_has_an_evaluator_and_the_reverse():
    value_nodes = {"TEX_IMAGE", "TEX_COORD", "UVMAP", "MAPPING", "MIX", "MIX_RGB", "VALTORGB", "MATH",
                   "INVERT", "GAMMA", "HUE_SAT", "SEPARATE_COLOR", "COMBINE_COLOR", "SEPXYZ", "COMBXYZ",
                   "RGB", "VALUE", "TEX_CHECKER", "FRESNEL", "LAYER_WEIGHT"}
    assert set(N.NODES) == value_nodes and value_nodes <= set(G.SUPPORTED)
    assert G.SUPPORTED["MIX"][0][:4] == ("Factor_Float", "Factor_Vector", "A_Float", "B_Float")
    assert G.SUPPORTED["MATH"] == (("Value", "Value_001", "Value_002"), ("Value",))


def test_an_empty_batch_evaluates_to_empty_arrays():
    ramp = {"interpolation": "LINEAR", "color_mode": "RGB", "positions": [0.0, 1.0], "colors": [[0, 0, 0, 1], [1, 1, 1, 1]]}
    nodes = [Node("UVMAP", props={"uv": "uv:UVMap"}),
             Node("MAPPING", {"Vector": Link(0, "UV"), "Rotation": (0.1, 0.2, 0.3)}),
             Node("VALTORGB", {"Fac": Link(1, "Vector")}, {"ramp": ramp}),
             Node("MIX", {"Factor_Float": 0.5, "A_Color": Link(2, "Color"), "B_Color": (1, 0, 0, 1)},
                  {"data_type": "RGBA", "blend_type": "HUE"})]
    got, ev = _eval(nodes, Link(3, "Result_Color"), "color", n=0, attributes={"uv:UVMap": np.zeros((0, 2), np.float32)})
    assert got.shape == (0, 3) and not ev.messages
