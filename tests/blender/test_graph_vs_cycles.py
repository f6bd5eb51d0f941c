"""The graph evaluator against Cycles itself: every value node, rendered.

One Cycles render holds every case: case c is a row of pixels, one emission-only quad per pixel
(orthographic camera, 1 unit = 1 pixel, box filter 0.01 px, 1 sample). Each quad has one UV over
its four corners, so the graph's input is exact wherever in the pixel the camera ray lands; the
node tree under test feeds the Emission Color (strength 1), so a pixel is the tree's value. The
same tree, read into a ``ShaderGraph`` by a small reader below, goes through ``Evaluation`` at the
same UVs. Cases cover every Math operation, every Mix blend mode (new Mix node and legacy MixRGB,
clamps), the ColorRamp interpolations, Hue/Saturation, Separate/Combine Color (RGB/HSV/HSL),
Invert, Gamma, Checker, Mapping (every vector type), Fresnel, Layer Weight and the Image
Texture's alpha association (Alpha output unused / used).
"""
import numpy as np

from ilv_engine.blender.reference import render_cycles
from ilv_engine.imageio import read_rgb
from ilv_engine.textures.graph import Evaluation, GraphInputs, Link, Node, ShaderGraph
from ilv_engine.textures.images import ImageTexture

POINTS = 16
_rng = np.random.default_rng(7)
UV = np.stack([(np.arange(POINTS) + _rng.uniform(0.1, 0.9, POINTS)) / POINTS,
               _rng.uniform(0.02, 0.98, POINTS)], axis=1).astype(np.float32)

PROPS = {"MIX": ("data_type", "blend_type", "factor_mode", "clamp_factor", "clamp_result"),
         "MIX_RGB": ("blend_type", "use_clamp"), "MATH": ("operation", "use_clamp"),
         "MAPPING": ("vector_type",), "SEPARATE_COLOR": ("mode",), "COMBINE_COLOR": ("mode",),
         "TEX_IMAGE": ("interpolation", "extension", "projection")}
IMPLICIT = {("TEX_CHECKER", "Vector"), ("TEX_IMAGE", "Vector")}


def read_graph(name, socket, images=()):
    """The ShaderGraph of the nodes upstream of Blender output ``socket`` (test-side reader);
    ``images``: the bpy images in the order of the ``ImageTexture`` list."""
    nodes, index = [], {}

    def visit(bnode):
        if bnode.name in index:
            return index[bnode.name]
        inputs = {}
        for s in bnode.inputs:
            if not s.enabled:
                continue
            if s.is_linked:
                link = s.links[0]
                inputs[s.identifier] = Link(visit(link.from_node), link.from_socket.identifier)
            elif (bnode.type, s.identifier) not in IMPLICIT and s.identifier != "Normal":
                v = s.default_value
                inputs[s.identifier] = tuple(v) if hasattr(v, "__len__") else float(v)
        props = {p: getattr(bnode, p) for p in PROPS.get(bnode.type, ())}
        if bnode.type == "TEX_IMAGE":
            props.update(image=list(images).index(bnode.image), alpha_mode=bnode.image.alpha_mode, uv="uv:UVMap")
        if bnode.type == "UVMAP":
            props["uv"] = "uv:" + bnode.uv_map
        if bnode.type == "VALTORGB":
            ramp = bnode.color_ramp
            props["ramp"] = {"interpolation": ramp.interpolation, "color_mode": ramp.color_mode,
                             "positions": [e.position for e in ramp.elements],
                             "colors": [tuple(e.color) for e in ramp.elements]}
        nodes.append(Node(bnode.type, inputs, props, bnode.name))
        index[bnode.name] = len(nodes) - 1
        return index[bnode.name]

    out = Link(visit(socket.node), socket.identifier)
    return ShaderGraph(name, nodes), out


# ---- the cases: f(tree, uv_x, uv_y) -> the Blender output socket under test ----------------------
def _in(node, identifier):
    return next(s for s in node.inputs if s.identifier == identifier)


def _out(node, identifier):
    return next(s for s in node.outputs if s.identifier == identifier)


def _node(tree, idname, inputs=(), **props):
    n = tree.nodes.new(idname)
    for key, value in props.items():
        setattr(n, key, value)
    for key, value in inputs:
        socket = n.inputs[key] if isinstance(key, int) else _in(n, key)
        if hasattr(value, "node"):
            tree.links.new(value, socket)
        else:
            socket.default_value = value
    return n


def _affine(tree, x, scale, offset):
    return _node(tree, "ShaderNodeMath", [(0, x), (1, scale), (2, offset)], operation="MULTIPLY_ADD").outputs[0]


def _colour(tree, x, y):
    return _node(tree, "ShaderNodeCombineXYZ", [("X", x), ("Y", y), ("Z", _affine(tree, x, -0.8, 0.9))]).outputs[0]


def math_case(op, clamp=False):
    def build(tree, x, y):
        a, b = _affine(tree, x, 4.0, -2.0), _affine(tree, y, 3.0, -1.0)
        return _node(tree, "ShaderNodeMath", [(0, a), (1, b), (2, 0.3)], operation=op, use_clamp=clamp).outputs[0]
    return build


def mix_case(mode, clamp_result=False, factor=0.7):
    def build(tree, x, y):
        n = _node(tree, "ShaderNodeMix", data_type="RGBA", blend_type=mode, clamp_result=clamp_result)
        tree.links.new(_colour(tree, x, y), _in(n, "A_Color"))
        tree.links.new(_colour(tree, y, _affine(tree, x, 0.5, 0.2)), _in(n, "B_Color"))
        _in(n, "Factor_Float").default_value = factor
        return _out(n, "Result_Color")
    return build


def mix_rgb_case(mode, clamp):
    def build(tree, x, y):
        n = _node(tree, "ShaderNodeMixRGB", [("Fac", _affine(tree, x, 1.4, -0.2))], blend_type=mode, use_clamp=clamp)
        tree.links.new(_colour(tree, x, y), n.inputs["Color1"])
        n.inputs["Color2"].default_value = (0.9, 0.25, 0.6, 1.0)
        return n.outputs["Color"]
    return build


def mix_other(data_type, factor_mode="UNIFORM"):
    def build(tree, x, y):
        n = _node(tree, "ShaderNodeMix", data_type=data_type, factor_mode=factor_mode, clamp_factor=False)
        suffix = "Float" if data_type == "FLOAT" else "Vector"
        tree.links.new(_affine(tree, x, 1.6, -0.3) if factor_mode == "UNIFORM" else _colour(tree, y, x),
                       _in(n, "Factor_Float" if factor_mode == "UNIFORM" else "Factor_Vector"))
        tree.links.new(_colour(tree, x, y) if suffix == "Vector" else y, _in(n, "A_" + suffix))
        _in(n, "B_" + suffix).default_value = 0.25 if suffix == "Float" else (0.9, -0.5, 0.3)
        return _out(n, "Result_" + suffix)
    return build


def ramp_case(interpolation):
    def build(tree, x, y):
        n = _node(tree, "ShaderNodeValToRGB", [("Fac", _affine(tree, x, 1.2, -0.1))])
        ramp = n.color_ramp
        ramp.interpolation = interpolation
        ramp.elements[0].position, ramp.elements[0].color = 0.15, (0.9, 0.1, 0.2, 1.0)
        ramp.elements[1].position, ramp.elements[1].color = 0.8, (0.1, 0.3, 0.9, 0.4)
        ramp.elements.new(0.45).color = (0.2, 0.95, 0.3, 0.7)
        return n.outputs["Color"]
    return build


def hue_sat(tree, x, y):
    return _node(tree, "ShaderNodeHueSaturation", [("Color", _colour(tree, x, y)), ("Hue", 0.3),
                                                   ("Saturation", 1.4), ("Value", 0.8), ("Fac", 0.9)]).outputs[0]


def separate_combine(mode):
    def build(tree, x, y):
        sep = _node(tree, "ShaderNodeSeparateColor", [("Color", _colour(tree, x, y))], mode=mode)
        comb = _node(tree, "ShaderNodeCombineColor", mode=mode)
        tree.links.new(sep.outputs[0], comb.inputs[0])
        tree.links.new(_affine(tree, sep.outputs[1], 0.7, 0.1), comb.inputs[1])
        tree.links.new(sep.outputs[2], comb.inputs[2])
        return comb.outputs[0]
    return build


def invert_gamma(tree, x, y):
    inv = _node(tree, "ShaderNodeInvert", [("Fac", 0.8), ("Color", _colour(tree, x, y))])
    return _node(tree, "ShaderNodeGamma", [("Color", inv.outputs[0]), ("Gamma", 2.2)]).outputs[0]


def checker(tree, x, y):
    uv = _node(tree, "ShaderNodeUVMap", uv_map="UVMap")
    return _node(tree, "ShaderNodeTexChecker", [("Vector", uv.outputs[0]), ("Scale", 3.0),
                                                ("Color1", (0.9, 0.2, 0.1, 1)), ("Color2", (0.1, 0.3, 0.8, 1))]).outputs[0]


def mapping(vector_type):
    def build(tree, x, y):
        n = _node(tree, "ShaderNodeMapping", vector_type=vector_type)
        tree.links.new(_colour(tree, x, y), n.inputs["Vector"])
        if vector_type in ("POINT", "TEXTURE"):
            n.inputs["Location"].default_value = (0.3, -0.2, 0.5)
        n.inputs["Rotation"].default_value = (0.4, -0.7, 1.1)
        n.inputs["Scale"].default_value = (1.5, 0.5, 2.0)
        return n.outputs[0]
    return build


def facing(idname, output, value):
    def build(tree, x, y):
        normal = _node(tree, "ShaderNodeCombineXYZ", [("X", 0.0), ("Y", 0.0), ("Z", _affine(tree, x, 1.0, 0.0))])
        n = _node(tree, idname, [("IOR" if idname.endswith("Fresnel") else "Blend", value)])
        tree.links.new(normal.outputs[0], _in(n, "Normal"))
        return n.outputs[output]
    return build


def _texture(bpy):
    """A 4 x 4 8-bit sRGB image with straight alpha; codes chosen so that Cycles' integer
    premultiplication (code * alpha / 255) is exact."""
    img = bpy.data.images.get("tex") or bpy.data.images.new("tex", 4, 4, alpha=True)
    codes = np.random.default_rng(3).integers(0, 18, (4, 4, 3)) * 15
    alpha = np.array([0, 51, 85, 153, 255])[np.random.default_rng(4).integers(0, 5, (4, 4, 1))]
    img.pixels.foreach_set((np.concatenate([codes, alpha], axis=2) / 255.0).astype(np.float32).ravel())
    img.alpha_mode = "STRAIGHT"
    return img


def image_case(alpha_linked):
    def build(tree, x, y):
        import bpy  # noqa: PLC0415

        n = tree.nodes.new("ShaderNodeTexImage")
        n.image, n.interpolation = _texture(bpy), "Closest"
        if not alpha_linked:
            return n.outputs["Color"]
        never = _node(tree, "ShaderNodeMath", [(0, n.outputs["Alpha"]), (1, 5.0)], operation="GREATER_THAN")
        mix = _node(tree, "ShaderNodeMix", data_type="RGBA")
        tree.links.new(never.outputs[0], _in(mix, "Factor_Float"))
        tree.links.new(n.outputs["Color"], _in(mix, "A_Color"))
        return _out(mix, "Result_Color")
    return build


MATH_OPS = ["ADD", "SUBTRACT", "MULTIPLY", "DIVIDE", "MULTIPLY_ADD", "POWER", "LOGARITHM", "SQRT",
            "INVERSE_SQRT", "ABSOLUTE", "EXPONENT", "MINIMUM", "MAXIMUM", "LESS_THAN", "GREATER_THAN",
            "SIGN", "COMPARE", "SMOOTH_MIN", "SMOOTH_MAX", "ROUND", "FLOOR", "CEIL", "TRUNC", "FRACT",
            "MODULO", "FLOORED_MODULO", "WRAP", "SNAP", "PINGPONG", "SINE", "COSINE", "TANGENT",
            "ARCSINE", "ARCCOSINE", "ARCTANGENT", "ARCTAN2", "SINH", "COSH", "TANH", "RADIANS", "DEGREES"]
BLEND_MODES = ["MIX", "DARKEN", "MULTIPLY", "BURN", "LIGHTEN", "SCREEN", "DODGE", "ADD", "OVERLAY",
               "SOFT_LIGHT", "LINEAR_LIGHT", "DIFFERENCE", "EXCLUSION", "SUBTRACT", "DIVIDE", "HUE",
               "SATURATION", "VALUE", "COLOR"]
CASES = ([(f"math {op}", math_case(op)) for op in MATH_OPS] + [("math clamp", math_case("MULTIPLY", True))]
         + [(f"mix {m}", mix_case(m)) for m in BLEND_MODES]
         + [("mix clamp result", mix_case("ADD", True, 1.0)), ("mix factor > 1", mix_case("SUBTRACT", False, 1.6))]
         + [(f"mixrgb {m}", mix_rgb_case(m, m in ("ADD", "DODGE"))) for m in ("MIX", "ADD", "OVERLAY", "DODGE", "HUE")]
         + [("mix float", mix_other("FLOAT")), ("mix vector", mix_other("VECTOR")),
            ("mix vector non-uniform", mix_other("VECTOR", "NON_UNIFORM"))]
         + [(f"ramp {m}", ramp_case(m)) for m in ("LINEAR", "CONSTANT", "EASE", "CARDINAL", "B_SPLINE")]
         + [("hue/saturation", hue_sat), ("invert+gamma", invert_gamma), ("checker", checker)]
         + [(f"separate/combine {m}", separate_combine(m)) for m in ("RGB", "HSV", "HSL")]
         + [(f"mapping {m}", mapping(m)) for m in ("POINT", "TEXTURE", "VECTOR", "NORMAL")]
         + [("fresnel", facing("ShaderNodeFresnel", "Fac", 1.45)),
            ("layer weight fresnel", facing("ShaderNodeLayerWeight", "Fresnel", 0.3)),
            ("layer weight facing", facing("ShaderNodeLayerWeight", "Facing", 0.7))]
         + [("image colour", image_case(False)), ("image colour, alpha linked", image_case(True))])


def _build_scene(bpy):
    import bmesh  # noqa: PLC0415

    scene = bpy.context.scene
    graphs = []
    for row, (name, build) in enumerate(CASES):
        mat = bpy.data.materials.new(name)
        tree = mat.node_tree if mat.node_tree else None
        if tree is None:
            mat.use_nodes = True
            tree = mat.node_tree
        for n in list(tree.nodes):
            tree.nodes.remove(n)
        out = tree.nodes.new("ShaderNodeOutputMaterial")
        emission = tree.nodes.new("ShaderNodeEmission")
        emission.inputs["Strength"].default_value = 1.0
        tree.links.new(emission.outputs[0], out.inputs["Surface"])
        sep = _node(tree, "ShaderNodeSeparateXYZ", [("Vector", _node(tree, "ShaderNodeUVMap", uv_map="UVMap").outputs[0])])
        socket = build(tree, sep.outputs["X"], sep.outputs["Y"])
        tree.links.new(socket, emission.inputs["Color"])
        graphs.append(read_graph(name, socket, list(bpy.data.images)))

        mesh = bpy.data.meshes.new(name)
        bm = bmesh.new()
        uv_layer = bm.loops.layers.uv.new("UVMap")
        for k in range(POINTS):
            verts = [bm.verts.new((k + dx, row + dy, 0.0)) for dx, dy in ((0, 0), (1, 0), (1, 1), (0, 1))]
            face = bm.faces.new(verts)
            for loop in face.loops:
                loop[uv_layer].uv = UV[k]
        bm.to_mesh(mesh)
        bm.free()
        mesh.materials.append(mat)
        scene.collection.objects.link(bpy.data.objects.new(name, mesh))

    cam = bpy.data.cameras.new("cam")
    cam.type = "ORTHO"
    cam.ortho_scale = float(max(POINTS, len(CASES)))
    cam_obj = bpy.data.objects.new("cam", cam)
    cam_obj.location = (POINTS / 2, len(CASES) / 2, 10.0)
    scene.collection.objects.link(cam_obj)
    scene.camera = cam_obj
    scene.render.resolution_x, scene.render.resolution_y = POINTS, len(CASES)
    scene.render.resolution_percentage = 100
    scene.render.engine = "CYCLES"
    scene.cycles.pixel_filter_type = "BOX"
    scene.cycles.filter_width = 0.01
    scene.cycles.max_bounces = 0
    scene.view_settings.view_transform = "Standard"
    if scene.world is not None:
        scene.world = None
    images = [ImageTexture.from_pixels(img.name, np.array(img.pixels[:], np.float32), *img.size,
                                       is_float=img.is_float, srgb=img.colorspace_settings.name == "sRGB")
              for img in bpy.data.images]
    return scene, graphs, images


def test_every_value_node_matches_cycles(factory, tmp_path):
    bpy = factory
    scene, graphs, images = _build_scene(bpy)
    render_cycles(scene, str(tmp_path / "graphs.exr"), samples=1)
    image = read_rgb(str(tmp_path / "graphs.exr"))[::-1]  # row 0 = the bottom row = case 0

    up = np.tile(np.float32([0.0, 0.0, 1.0]), (POINTS, 1))
    inputs = GraphInputs(p=np.zeros((POINTS, 3), np.float32), ns=up, ng=up, wo=up,
                         attribute={"uv:UVMap": UV}.get, images=images)
    failures = []
    for row, (name, (graph, out)) in enumerate(zip([c[0] for c in CASES], graphs)):
        ev = Evaluation(graph, inputs)
        ours = ev.value(out, "color")
        assert not ev.messages, (name, ev.messages)
        cycles = image[row]
        bad = ~np.isclose(ours, cycles, rtol=1e-3, atol=2e-5)
        if bad.any():
            k = int(np.argwhere(bad)[0][0])
            failures.append(f"{name}: uv {UV[k].tolist()} ours {ours[k].tolist()} cycles {cycles[k].tolist()}")
    assert not failures, "\n".join(failures)


def test_the_reader_sees_enabled_sockets_only(factory):
    """The test's reader gives the evaluator Blender's identifiers (a guard for the test above)."""
    bpy = factory
    mat = bpy.data.materials.new("m")
    if mat.node_tree is None:
        mat.use_nodes = True
    n = mat.node_tree.nodes.new("ShaderNodeMix")
    n.data_type = "RGBA"
    graph, out = read_graph("m", _out(n, "Result_Color"))
    assert out.socket == "Result_Color"
    assert set(graph.nodes[0].inputs) == {"Factor_Float", "A_Color", "B_Color"}


def test_colorband_is_blenders_own(factory):
    """``nodes.colorband`` against ``ColorRamp.evaluate`` (BKE_colorband_evaluate) for every
    interpolation, stops away from 0 and 1, positions outside [0, 1] and on the stops."""
    from ilv_engine.textures.nodes import colorband  # noqa: PLC0415

    bpy = factory
    mat = bpy.data.materials.new("ramp")
    if mat.node_tree is None:
        mat.use_nodes = True
    ramp = mat.node_tree.nodes.new("ShaderNodeValToRGB").color_ramp
    stops = [(0.12, (0.9, 0.1, 0.2, 1.0)), (0.4, (0.2, 0.95, 0.3, 0.6)), (0.55, (0.0, 0.1, 0.0, 0.2)),
             (0.85, (0.1, 0.3, 0.9, 0.4))]
    ramp.elements[0].position, ramp.elements[0].color = stops[0]
    ramp.elements[1].position, ramp.elements[1].color = stops[-1]
    for p, c in stops[1:-1]:
        ramp.elements.new(p).color = c
    x = np.concatenate([np.linspace(-0.2, 1.2, 141), [s[0] for s in stops]]).astype(np.float32)
    for mode in ("LINEAR", "CONSTANT", "EASE", "CARDINAL", "B_SPLINE"):
        ramp.interpolation = mode
        blender = np.array([ramp.evaluate(float(v)) for v in x])
        ours = colorband([e.position for e in ramp.elements], [tuple(e.color) for e in ramp.elements], mode, x)
        assert np.allclose(ours, blender, atol=2e-6), (mode, np.abs(ours - blender).max())
