"""Export of textured materials, images, per-corner attributes and image worlds (headless Blender).

Each test starts from an empty factory file (the ``factory`` fixture) and keeps its scene tiny.
"""
import math
import os

import numpy as np
import pytest

from ilv_engine.blender import export
from ilv_engine.blender.export.graphs import GraphBuilder
from ilv_engine.blender.export.images import MAX_SIDE, image_texture
from ilv_engine.environment import Environment
from ilv_engine.textures.graph import GraphError, Link


# --------------------------------------------------------------------------- helpers

def _export(bpy):
    return export.export_scene(bpy.context.evaluated_depsgraph_get(), camera=False)


def _plane(bpy, **kw):
    bpy.ops.mesh.primitive_plane_add(**kw)  # has the render-active UV map "UVMap"
    return bpy.context.object


def _new_material(bpy, name):
    """A material with its node tree on (4.2-4.5 need ``use_nodes``; 5.0 always has it)."""
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    return mat


def _image(bpy, name, width=4, height=2, seed=0, float_buffer=False):
    img = bpy.data.images.new(name, width, height, alpha=True, float_buffer=float_buffer)
    px = np.random.default_rng(seed).random(width * height * 4).astype(np.float32)
    px[3::4] = 1.0  # opaque: the Color output is then the colour itself
    img.pixels.foreach_set(px)
    img.pack()
    return img


def _textured(bpy, name, image, socket="Base Color"):
    """A Principled material with an Image Texture of ``image`` on ``socket``."""
    mat = _new_material(bpy, name)
    tree = mat.node_tree
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    tex = tree.nodes.new("ShaderNodeTexImage")
    tex.image = image
    tree.links.new(tex.outputs["Color"], bsdf.inputs[socket])
    return mat, bsdf, tex


def _graph_node(model, material_name, node_type):
    row = model.materials.names.index(material_name)
    graph = model.material_graphs[row]
    return graph, next(n for n in graph.nodes if n.type == node_type)


def _mesh_corner_uvs(obj):
    mesh = obj.data
    loops = np.array([t.loops[:] for t in mesh.loop_triangles])
    uv = np.array([d.uv[:] for d in mesh.uv_layers.active.data], np.float32)
    return uv[loops]


# --------------------------------------------------------------------------- materials and UVs

def test_image_texture_on_base_color_gives_a_graph_and_uvs(factory):
    bpy = factory
    obj = _plane(bpy)
    img = _image(bpy, "Checker")
    mat, _, _ = _textured(bpy, "Tex", img)
    obj.data.materials.append(mat)
    model = _export(bpy)
    graph, tex = _graph_node(model, "Tex", "TEX_IMAGE")
    assert graph.surface is not None and graph.nodes[graph.surface.node].type == "BSDF_PRINCIPLED"
    texture = model.images[tex.props["image"]]
    assert (texture.width, texture.height) == (4, 2)
    assert tex.props["uv"] == "uv:" and "Vector" not in tex.inputs
    uv = model.attributes["uv:"]
    assert uv.shape == (model.triangle_count, 3, 2) and uv.dtype == np.float32
    np.testing.assert_allclose(uv, _mesh_corner_uvs(obj), atol=1e-6)
    # the constant row is the graph with the image replaced by its mean colour
    row = model.materials.names.index("Tex")
    np.testing.assert_allclose(model.materials.base_color[row], texture.mean[:3], atol=1e-5)
    assert not [m for m in model.messages if m.startswith("Material")]


def test_materials_sharing_an_image_share_one_texture(factory):
    bpy = factory
    img = _image(bpy, "Shared")
    a, b = _plane(bpy), _plane(bpy, location=(3, 0, 0))
    a.data.materials.append(_textured(bpy, "A", img)[0])
    b.data.materials.append(_textured(bpy, "B", img, socket="Roughness")[0])
    model = _export(bpy)
    assert len(model.images) == 1
    assert {_graph_node(model, n, "TEX_IMAGE")[1].props["image"] for n in ("A", "B")} == {0}


def test_constant_materials_have_no_graph(factory):
    bpy = factory
    obj = _plane(bpy)
    obj.data.materials.append(_new_material(bpy, "Plain"))
    model = _export(bpy)
    assert model.material_graphs == {} and model.attributes == {} and model.images == []


def test_normal_map_gives_world_tangents(factory):
    bpy = factory
    obj = _plane(bpy, rotation=(0.0, 0.0, math.pi / 2))
    mat, bsdf, tex = _textured(bpy, "Bumpy", _image(bpy, "Normals"), socket="Roughness")
    nmap = mat.node_tree.nodes.new("ShaderNodeNormalMap")
    mat.node_tree.links.new(tex.outputs["Color"], nmap.inputs["Color"])
    mat.node_tree.links.new(nmap.outputs["Normal"], bsdf.inputs["Normal"])
    obj.data.materials.append(mat)
    model = _export(bpy)
    _, node = _graph_node(model, "Bumpy", "NORMAL_MAP")
    assert node.props["uv"] == "uv:"
    tangent = model.attributes["tangent:"]
    assert tangent.shape == (model.triangle_count, 3, 4)
    # the plane's U runs along local +X; the object is turned 90 degrees about Z: world +Y
    np.testing.assert_allclose(tangent[..., :3].reshape(-1, 3), np.tile([0, 1, 0], (6, 1)), atol=1e-5)
    np.testing.assert_allclose(np.abs(tangent[..., 3]), 1.0)
    assert not obj.data.loops[0].tangent[:] != (0.0, 0.0, 0.0)  # the user's mesh got no tangents


def test_mirrored_instance_flips_the_bitangent_sign(factory):
    bpy = factory
    mat, bsdf, tex = _textured(bpy, "N", _image(bpy, "Normals"), socket="Roughness")
    nmap = mat.node_tree.nodes.new("ShaderNodeNormalMap")
    mat.node_tree.links.new(tex.outputs["Color"], nmap.inputs["Color"])
    mat.node_tree.links.new(nmap.outputs["Normal"], bsdf.inputs["Normal"])
    a = _plane(bpy)
    a.data.materials.append(mat)
    b = bpy.data.objects.new("Mirror", a.data)
    b.scale = (-1.0, 1.0, 1.0)
    bpy.context.scene.collection.objects.link(b)
    model = _export(bpy)
    sign = model.attributes["tangent:"][..., 3]
    for obj, expected in ((a, 1.0), (b, -1.0)):
        i = model.object_names.index(obj.name)
        rows = sign[model.object_index == i]
        np.testing.assert_allclose(rows, expected * sign[model.object_index == model.object_names.index(a.name)])


def test_generated_and_object_coordinates(factory):
    bpy = factory
    obj = _plane(bpy, size=4.0, location=(10, 0, 0))
    mat, _, tex = _textured(bpy, "Gen", _image(bpy, "G"))
    coords = mat.node_tree.nodes.new("ShaderNodeTexCoord")
    mat.node_tree.links.new(coords.outputs["Generated"], tex.inputs["Vector"])
    obj.data.materials.append(mat)
    model = _export(bpy)
    assert set(model.attributes) == {"generated"}
    gen = model.attributes["generated"].reshape(-1, 3)
    local = model.triangles.reshape(-1, 3) - np.array([10, 0, 0], np.float32)
    np.testing.assert_allclose(gen[:, :2], (local[:, :2] + 2.0) / 4.0, atol=1e-6)
    np.testing.assert_allclose(gen[:, 2], 0.5, atol=1e-6)  # a flat axis maps to the middle


def test_missing_uv_map_reads_zeros_with_a_message(factory):
    bpy = factory
    obj = _plane(bpy)
    obj.data.uv_layers.remove(obj.data.uv_layers[0])
    obj.data.materials.append(_textured(bpy, "Tex", _image(bpy, "I"))[0])
    model = _export(bpy)
    np.testing.assert_array_equal(model.attributes["uv:"], 0.0)
    assert len([m for m in model.messages if "no UV map" in m and obj.name in m]) == 1


def test_unsupported_node_falls_back_with_one_warning(factory):
    bpy = factory
    mat = _new_material(bpy, "Noisy")
    mat.diffuse_color = (0.5, 0.25, 0.125, 1.0)
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    noise = mat.node_tree.nodes.new("ShaderNodeTexNoise")
    mat.node_tree.links.new(noise.outputs["Fac"], bsdf.inputs["Roughness"])
    for loc in ((0, 0, 0), (3, 0, 0)):
        _plane(bpy, location=loc).data.materials.append(mat)
    model = _export(bpy)
    warnings = [m for m in model.messages if m.startswith("Material 'Noisy'")]
    assert len(warnings) == 1 and "'Noise Texture'" in warnings[0] and "TEX_NOISE" in warnings[0]
    assert model.material_graphs == {}
    np.testing.assert_allclose(model.materials.base_color[0], [0.5, 0.25, 0.125], atol=1e-6)


def test_node_loop_gives_a_message_not_a_traceback(factory):
    bpy = factory
    mat = _new_material(bpy, "Loop")
    tree = mat.node_tree
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    a, b = tree.nodes.new("ShaderNodeMath"), tree.nodes.new("ShaderNodeMath")
    tree.links.new(a.outputs[0], b.inputs[0])
    tree.links.new(b.outputs[0], a.inputs[0])  # Blender marks the link closing the loop invalid
    tree.links.new(a.outputs[0], bsdf.inputs["Roughness"])
    _plane(bpy).data.materials.append(mat)
    model = _export(bpy)
    assert len([m for m in model.messages if m.startswith("Material 'Loop'") and "loop" in m]) == 1
    assert len(model.materials) == 1


class _Socket:
    def __init__(self, identifier, links=()):
        self.identifier = self.name = identifier
        self.links, self.enabled, self.hide_value, self.default_value = list(links), True, False, 0.5


class _FakeLink:
    def __init__(self, node, socket):
        self.from_node, self.from_socket, self.is_muted, self.is_valid = node, socket, False, True


class _FakeMath:
    """A Math node with the RNA surface GraphBuilder reads."""
    type, mute = "MATH", False

    class bl_rna:
        base, properties = None, []

    def __init__(self, name):
        self.name = name
        self.inputs = [_Socket("Value"), _Socket("Value_001")]
        self.outputs = [_Socket("Value")]

    def as_pointer(self):
        return id(self)


def test_a_valid_node_loop_raises_graph_error():
    """Blender invalidates loop links, but a loop that reaches the walk anyway is a GraphError."""
    a, b = _FakeMath("A"), _FakeMath("B")
    a.inputs[0].links = [_FakeLink(b, b.outputs[0])]
    b.inputs[0].links = [_FakeLink(a, a.outputs[0])]
    out = _Socket("Surface", [_FakeLink(a, a.outputs[0])])
    with pytest.raises(GraphError, match="loop"):
        GraphBuilder("Fake", lambda image: 0).build(out)


def _mix_of(bpy, name, first, second, fac):
    """A material whose Surface is a Mix Shader (``fac``) of two new shader nodes of the given
    types, on a new plane; returns the two shader nodes."""
    mat = _new_material(bpy, name)
    tree = mat.node_tree
    for n in [n for n in tree.nodes if n.type != "OUTPUT_MATERIAL"]:
        tree.nodes.remove(n)
    out = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
    mix = tree.nodes.new("ShaderNodeMixShader")
    a, b = tree.nodes.new(first), tree.nodes.new(second)
    mix.inputs["Fac"].default_value = fac
    tree.links.new(a.outputs[0], mix.inputs[1])
    tree.links.new(b.outputs[0], mix.inputs[2])
    tree.links.new(mix.outputs[0], out.inputs["Surface"])
    _plane(bpy).data.materials.append(mat)
    return a, b


def test_mix_shader_of_constant_shaders_is_a_graph(factory):
    bpy = factory
    red, blue = _mix_of(bpy, "Half", "ShaderNodeBsdfDiffuse", "ShaderNodeBsdfDiffuse", 0.25)
    red.inputs["Color"].default_value = (1, 0, 0, 1)
    blue.inputs["Color"].default_value = (0, 0, 1, 1)
    model = _export(bpy)
    assert 0 in model.material_graphs
    np.testing.assert_allclose(model.materials.base_color[0], [0.75, 0, 0.25], atol=1e-6)


def test_constant_row_of_a_half_transparent_mix_is_the_opaque_part_over_the_opacity(factory):
    """Mix Shader (0.5) of a red Diffuse and a Transparent BSDF: the constant row is red at opacity 0.5,
    as the per-point rows of ``closures.py`` give it (the alpha test keeps half the hits, shaded red)."""
    from ilv_engine.materials import MaterialTable
    from ilv_engine.textures import closures
    from ilv_engine.textures.graph import Evaluation, GraphInputs

    bpy = factory
    red, _ = _mix_of(bpy, "Veil", "ShaderNodeBsdfDiffuse", "ShaderNodeBsdfTransparent", 0.5)
    red.inputs["Color"].default_value = (1, 0, 0, 1)
    model = _export(bpy)
    row = MaterialTable.build(model.materials)
    np.testing.assert_allclose(model.materials.base_color[0], [1, 0, 0], atol=1e-6)
    assert abs(float(model.materials.alpha[0]) - 0.5) < 1e-6
    ev = Evaluation(model.material_graphs[0], GraphInputs.single(model.images, lambda key: None))
    point, _ = closures.evaluate(ev)
    np.testing.assert_allclose(row.kd[0], point.kd[0], atol=1e-6)
    np.testing.assert_allclose(row.opacity[0], point.opacity[0], atol=1e-6)


def test_group_and_muted_nodes_are_read_through(factory):
    bpy = factory
    group = bpy.data.node_groups.new("Half", "ShaderNodeTree")
    group.interface.new_socket("In", in_out="INPUT", socket_type="NodeSocketFloat")
    group.interface.new_socket("Out", in_out="OUTPUT", socket_type="NodeSocketFloat")
    gin, gout = group.nodes.new("NodeGroupInput"), group.nodes.new("NodeGroupOutput")
    math_node = group.nodes.new("ShaderNodeMath")
    math_node.operation = "MULTIPLY"
    math_node.inputs[1].default_value = 0.5
    group.links.new(gin.outputs[0], math_node.inputs[0])
    group.links.new(math_node.outputs[0], gout.inputs[0])
    mat, bsdf, tex = _textured(bpy, "Grouped", _image(bpy, "I"), socket="Metallic")
    tree = mat.node_tree
    gnode = tree.nodes.new("ShaderNodeGroup")
    gnode.node_tree = group
    muted = tree.nodes.new("ShaderNodeMix")  # muted: passes its A (float) through
    muted.mute = True
    socket = {s.identifier: s for s in list(muted.inputs) + list(muted.outputs)}
    tree.links.new(tex.outputs["Alpha"], socket["A_Float"])
    tree.links.new(socket["Result_Float"], gnode.inputs[0])
    tree.links.new(gnode.outputs[0], bsdf.inputs["Roughness"])
    _plane(bpy).data.materials.append(mat)
    model = _export(bpy)
    graph, node = _graph_node(model, "Grouped", "MATH")
    assert node.props["operation"] == "MULTIPLY" and node.inputs["Value_001"] == pytest.approx(0.5)
    src = node.inputs["Value"]
    assert isinstance(src, Link) and graph.nodes[src.node].type == "TEX_IMAGE" and src.socket == "Alpha"
    assert {n.type for n in graph.nodes} == {"TEX_IMAGE", "MATH", "BSDF_PRINCIPLED"}


# --------------------------------------------------------------------------- images

def test_bad_images_give_messages_and_pink(factory):
    bpy = factory
    missing = bpy.data.images.new("Gone", 4, 4)
    missing.filepath = "/nonexistent/gone.png"
    missing.source = "FILE"
    udim = bpy.data.images.new("Tiles", 8, 4, tiled=True)
    udim.tiles.new(1002)
    for i, img in enumerate((missing, udim)):
        _plane(bpy, location=(3 * i, 0, 0)).data.materials.append(_textured(bpy, img.name, img)[0])
    model = _export(bpy)
    gone = model.images[_graph_node(model, "Gone", "TEX_IMAGE")[1].props["image"]]
    assert (gone.width, gone.height) == (1, 1)
    np.testing.assert_allclose(gone.data[0, 0], [1, 0, 1, 1])
    assert len([m for m in model.messages if "'Gone'" in m and "pink" in m]) == 1
    tiles = model.images[_graph_node(model, "Tiles", "TEX_IMAGE")[1].props["image"]]
    assert (tiles.width, tiles.height) == (8, 4)  # its first tile
    assert len([m for m in model.messages if "'Tiles'" in m and "UDIM" in m]) == 1


class _Pixels:
    def __init__(self, data):
        self.data = data

    def __len__(self):
        return len(self.data)

    def foreach_get(self, out):
        out[:] = self.data


class _FakeImage:
    def __init__(self, name, width, height, data):
        self.name, self.size, self.pixels = name, (width, height), _Pixels(data)
        self.source, self.filepath, self.is_float, self.alpha_mode = "GENERATED", "", False, "STRAIGHT"
        self.colorspace_settings = type("CS", (), {"name": "sRGB"})()
        self.tiles = []


def test_empty_and_huge_images():
    messages = []
    tex = image_texture(_FakeImage("Empty", 0, 0, np.zeros(0, np.float32)), messages)
    assert (tex.width, tex.height) == (1, 1) and "pink" in messages[-1] and "'Empty'" in messages[-1]
    wide = MAX_SIDE + 8
    data = np.tile(np.arange(wide, dtype=np.float32) / wide, (2, 1))
    rgba = np.repeat(data[..., None], 4, axis=2).ravel()
    tex = image_texture(_FakeImage("Huge", wide, 2, rgba), messages)
    assert (tex.width, tex.height) == (wide // 2, 1) and "'Huge'" in messages[-1]
    np.testing.assert_allclose(tex.data[0, :, 0], data[0, ::2] * 255, atol=0.51)


def test_colour_spaces(factory):
    bpy = factory
    spaces = {"sRGB": True, "Non-Color": False, "Linear Rec.709": False, "Filmic sRGB": True}
    messages = []
    for name, srgb in spaces.items():
        img = bpy.data.images.new(name, 2, 2)
        img.colorspace_settings.name = name
        tex = image_texture(img, messages)
        assert tex.lut[0, 128] != pytest.approx(128 / 255) if srgb else tex.lut[0, 128] == pytest.approx(128 / 255)
    assert len(messages) == 1 and "Filmic sRGB" in messages[0]


def test_export_leaves_images_unchanged(factory, tmp_path):
    bpy = factory
    packed = _image(bpy, "Packed")
    on_disk = _image(bpy, "OnDisk", 8, 8, seed=3)
    on_disk.unpack(method="REMOVE")
    path = str(tmp_path / "on_disk.png")
    on_disk.filepath_raw, on_disk.file_format = path, "PNG"
    on_disk.save()
    assert os.path.exists(path)
    for i, img in enumerate((packed, on_disk)):
        _plane(bpy, location=(3 * i, 0, 0)).data.materials.append(_textured(bpy, img.name, img)[0])

    def state():
        out = {}
        for img in bpy.data.images:
            px = np.empty(len(img.pixels), np.float32)
            img.pixels.foreach_get(px)
            out[img.name] = (px, img.is_dirty, img.packed_file is not None, img.filepath, tuple(img.size),
                             img.source, img.colorspace_settings.name)
        return out

    before = state()
    model = _export(bpy)
    assert len(model.images) == 2
    after = state()
    assert before.keys() == after.keys()
    for name in before:
        np.testing.assert_array_equal(before[name][0], after[name][0])
        assert before[name][1:] == after[name][1:]


# --------------------------------------------------------------------------- worlds

def _world(bpy):
    world = bpy.data.worlds.new("World")
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    bpy.context.scene.world = world
    bg = next(n for n in world.node_tree.nodes if n.type == "BACKGROUND")
    return world, bg


@pytest.mark.parametrize("vector_type", ["POINT", "TEXTURE"])
def test_hdri_world_gives_an_environment(factory, vector_type):
    bpy = factory
    world, bg = _world(bpy)
    tree = world.node_tree
    env = tree.nodes.new("ShaderNodeTexEnvironment")
    env.image = bpy.data.images.load(os.path.join(
        bpy.utils.system_resource("DATAFILES", path="studiolights/world"), "forest.exr"))
    mapping = tree.nodes.new("ShaderNodeMapping")
    mapping.vector_type = vector_type
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, math.pi / 2)
    coords = tree.nodes.new("ShaderNodeTexCoord")
    tree.links.new(coords.outputs["Generated"], mapping.inputs["Vector"])
    tree.links.new(mapping.outputs["Vector"], env.inputs["Vector"])
    tree.links.new(env.outputs["Color"], bg.inputs["Color"])
    bg.inputs["Strength"].default_value = 2.0
    model = _export(bpy)
    e = model.environment
    assert isinstance(e, Environment) and e.is_textured
    assert (e.image.width, e.image.height) == (1024, 512) and e.image.is_float
    rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(e.rotation, rz if vector_type == "POINT" else rz.T, atol=1e-6)
    np.testing.assert_allclose(model.world, 2.0 * e.image.mean[:3], rtol=1e-5)
    assert not [m for m in model.messages if m.startswith("World")]


def test_sky_texture_gives_a_map_and_a_warning(factory):
    bpy = factory
    world, bg = _world(bpy)
    sky = world.node_tree.nodes.new("ShaderNodeTexSky")
    world.node_tree.links.new(sky.outputs["Color"], bg.inputs["Color"])
    model = _export(bpy)
    e = model.environment
    assert isinstance(e, Environment) and e.is_textured and not e.is_black
    up, down = e.radiance(np.array([[0.0, 0.3, 0.95], [0.0, 0.3, -0.95]]))
    assert up[2] > up[0] and up.sum() > down.sum()  # a blue zenith over a darker ground
    assert len([m for m in model.messages if m.startswith("World") and "Sky Texture" in m]) == 1


def test_kept_images_are_reused_until_an_image_changes(factory):
    """The viewport keeps converted images between exports: an unchanged image is not read again (the
    same ImageTexture comes back), a dirty one (edited, not saved) is read every time, and one whose
    stamp changed (here its colour space) is converted again."""
    from ilv_engine.blender.export import export_scene

    bpy = factory
    img = _image(bpy, "Kept")
    _plane(bpy).data.materials.append(_textured(bpy, "K", img)[0])
    kept = {}

    def export():
        return export_scene(bpy.context.evaluated_depsgraph_get(), camera=False, kept_images=kept)

    first = export().images[0]
    assert len(kept) == 1 and export().images[0] is first  # reused, not read again
    assert export_scene(bpy.context.evaluated_depsgraph_get(), camera=False).images[0] is not first  # F12: fresh
    img.colorspace_settings.name = "Non-Color"
    second = export().images[0]
    assert second is not first and second.digest != first.digest
    px = np.zeros(len(img.pixels), np.float32)
    img.pixels.foreach_set(px)  # an edit in memory: the image is dirty now
    assert img.is_dirty
    third = export().images[0]
    assert third is not second and float(np.abs(third.mean).max()) == 0.0
