"""The user-scene builders (textures, normal and bump maps, alpha cut-outs, HDRI worlds):
what each builds, that its textures are images packed into the file and linked where they should
be, that the .blend is self-contained, and a tiny Cycles render of each. Also the numpy texture
and shape generators they use."""
import os

import numpy as np
import pytest

import sample_scenes
from sample_scenes import common, foliage, shapes, textures

USER_SCENES = ["textured_interior", "product_shot", "foliage"]
DATA_IMAGES = {"Wood Roughness", "Brick Normal", "Plaster Normal", "Brushed Roughness", "Tread Height"}
WORLD_HDRI = {"textured_interior": "city.exr", "product_shot": "studio.exr"}
MATERIALS = {
    "textured_interior": {"Wood Floor", "Table Wood", "Rug", "Brick", "Plaster", "Ceiling", "Cabinet"},
    "product_shot": {"Backdrop", "Brushed Metal", "Glass", "Rubber"},
    "foliage": {"Ground", "Bark", "Leaf"},
}


def _linked(socket):
    """The (node, output identifier) linked into an input socket (exactly one link)."""
    assert socket.is_linked, f"{socket.node.name}.{socket.identifier} is not linked"
    link = socket.links[0]
    return link.from_node, link.from_socket.identifier


def _image_into(mat, input_name, output="Color"):
    """The image of the Image Texture node linked (its ``output``) into the BSDF's input."""
    node, out = _linked(common.bsdf_of(mat).inputs[input_name])
    assert node.type == "TEX_IMAGE" and out == output
    return node.image


def _used_materials(scene):
    return {slot.material.name for obj in scene.objects if obj.type == "MESH" for slot in obj.material_slots}


# --- every user scene -----------------------------------------------------------

@pytest.mark.parametrize("name", USER_SCENES)
def test_builds_textured_and_packed(factory, name):
    bpy = factory
    scene = sample_scenes.build(name, resolution=(48, 32))
    assert scene.name == "Scene" and scene.get("ilv_scene_name") == name
    assert (scene.render.resolution_x, scene.render.resolution_y) == (48, 32)
    assert scene.render.engine == "CYCLES" and scene.cycles.device == "CPU"
    assert scene.camera is not None and scene.camera.type == "CAMERA"
    assert _used_materials(scene) == MATERIALS[name]
    # every mesh has one UV map, render-active, a coordinate for every face corner, all finite
    for obj in scene.objects:
        if obj.type != "MESH":
            continue
        mesh = obj.data
        assert [uv.name for uv in mesh.uv_layers] == ["UVMap"] and mesh.uv_layers[0].active_render
        uv = np.empty(2 * len(mesh.loops), dtype=np.float32)
        mesh.uv_layers[0].uv.foreach_get("vector", uv)
        assert np.all(np.isfinite(uv)) and np.ptp(uv) > 0
    # every image is used, packed, and in the colour space of what it holds
    textured = [n for m in bpy.data.materials if m.node_tree for n in m.node_tree.nodes if n.type == "TEX_IMAGE"]
    assert textured and all(n.image is not None for n in textured)
    for image in bpy.data.images:
        assert image.packed_file is not None and image.packed_file.size > 0, image.name
        assert image.users > 0
        if image.name.endswith(".exr"):
            assert image.colorspace_settings.name != "Non-Color" and image.is_float
        else:
            expected = "Non-Color" if image.name in DATA_IMAGES else "sRGB"
            assert image.colorspace_settings.name == expected, image.name
            assert image.size[0] >= 64 and image.size[1] >= 64


@pytest.mark.parametrize("name", sorted(WORLD_HDRI))
def test_hdri_world(factory, name):
    scene = sample_scenes.build(name)
    out = next(n for n in scene.world.node_tree.nodes if n.type == "OUTPUT_WORLD")
    bg, _ = _linked(out.inputs["Surface"])
    assert bg.type == "BACKGROUND" and bg.inputs["Strength"].default_value > 0
    env, socket = _linked(bg.inputs["Color"])
    assert env.type == "TEX_ENVIRONMENT" and socket == "Color" and env.projection == "EQUIRECTANGULAR"
    assert env.image.name == WORLD_HDRI[name] and env.image.packed_file is not None
    assert os.path.samefile(env.image.filepath, common.studio_light_path(WORLD_HDRI[name][:-4]))
    mapping, _ = _linked(env.inputs["Vector"])
    assert mapping.type == "MAPPING" and mapping.vector_type == "POINT"
    coords, socket = _linked(mapping.inputs["Vector"])
    assert coords.type == "TEX_COORD" and socket == "Generated"
    assert max(scene.world.color) > 0.01  # the viewport's colour: the map's mean


def test_hdri_missing_falls_back_to_a_colour(factory, capsys):
    scene = sample_scenes.build("product_shot", hdri="no_such_hdri")
    assert "no_such_hdri" in capsys.readouterr().out
    types = {n.type for n in scene.world.node_tree.nodes}
    assert types == {"BACKGROUND", "OUTPUT_WORLD"}


@pytest.mark.parametrize("name", USER_SCENES)
def test_blend_is_self_contained(factory, name, tmp_path):
    bpy = factory
    sample_scenes.build(name)
    path = common.save(str(tmp_path / f"{name}.blend"))
    assert os.path.getsize(path) < 4e6
    bpy.ops.wm.open_mainfile(filepath=path)
    images = list(bpy.data.images)
    assert images and all(im.packed_file is not None for im in images)
    for image in images:  # the pixels come from the file itself
        px = np.empty(image.size[0] * image.size[1] * image.channels, dtype=np.float32)
        image.pixels.foreach_get(px)
        assert np.isfinite(px).all() and px.max() > 0


@pytest.mark.parametrize("name", USER_SCENES)
def test_tiny_cycles_render(factory, name, tmp_path):
    bpy = factory
    scene = sample_scenes.build(name, resolution=(24, 24))
    scene.cycles.samples = 4
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.filepath = str(tmp_path / f"{name}.exr")
    bpy.ops.render.render(write_still=True, scene=scene.name)
    img = bpy.data.images.load(scene.render.filepath)
    px = np.empty(24 * 24 * img.channels, dtype=np.float32)
    img.pixels.foreach_get(px)
    rgb = px.reshape(24, 24, -1)[..., :3]
    assert np.all(np.isfinite(rgb)) and rgb.mean() > 0.03
    assert (rgb.sum(axis=-1) > 0).mean() > 0.9  # lit almost everywhere: no black holes


def test_load_scene_by_name(factory):
    from ilv_engine.blender.scenes import load_scene

    scene = load_scene("foliage", (16, 12))
    assert (scene.render.resolution_x, scene.render.resolution_y) == (16, 12)
    assert "Leaves" in scene.objects


# --- each scene's materials and layout -----------------------------------------------

def test_interior(factory):
    bpy = factory
    scene = sample_scenes.build("textured_interior")
    floor, table = bpy.data.materials["Wood Floor"], bpy.data.materials["Table Wood"]
    assert _image_into(floor, "Base Color").name == "Wood Boards"
    assert _image_into(floor, "Roughness").name == "Wood Roughness"
    # one image shared by two materials
    assert _image_into(table, "Base Color") == _image_into(floor, "Base Color")
    for wall, image in (("Brick", "Brick Normal"), ("Plaster", "Plaster Normal")):
        mat = bpy.data.materials[wall]
        assert _image_into(mat, "Base Color").name == wall + " Colour"
        nmap, _ = _linked(common.bsdf_of(mat).inputs["Normal"])
        assert nmap.type == "NORMAL_MAP" and nmap.space == "TANGENT"
        tex, _ = _linked(nmap.inputs["Color"])
        assert tex.type == "TEX_IMAGE" and tex.image.name == image
    assert _image_into(bpy.data.materials["Rug"], "Base Color").name == "Rug Pattern"
    lights = [o for o in scene.objects if o.type == "LIGHT"]
    assert len(lights) == 1 and lights[0].data.type == "AREA"
    # the room is closed but for the window: from the room's centre, a ray through the window
    # leaves the room, rays at the walls beside it do not; the camera is inside
    depsgraph = bpy.context.evaluated_depsgraph_get()
    centre = (0.0, 0.0, 1.5)
    hit = scene.ray_cast(depsgraph, centre, (1.0, 0.0, 0.0))[0]
    assert not hit
    for d in ((1.0, 0.6, 0.0), (1.0, 0.0, -0.6), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0),
              (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)):
        assert scene.ray_cast(depsgraph, centre, d)[0], d
    cam = np.array(scene.camera.location)
    assert np.all(cam > (-2.0, -2.5, 0.0)) and np.all(cam < (2.0, 2.5, 2.6))


def test_product_shot(factory):
    bpy = factory
    scene = sample_scenes.build("product_shot")
    metal = common.bsdf_of(bpy.data.materials["Brushed Metal"])
    assert metal.inputs["Metallic"].default_value == 1.0
    assert metal.inputs["Roughness"].default_value == pytest.approx(0.25)
    assert _image_into(bpy.data.materials["Brushed Metal"], "Roughness").name == "Brushed Roughness"
    glass = common.bsdf_of(bpy.data.materials["Glass"])
    assert glass.inputs["Transmission Weight"].default_value == 1.0
    rubber = common.bsdf_of(bpy.data.materials["Rubber"])
    assert rubber.type == "BSDF_DIFFUSE" and max(rubber.inputs["Color"].default_value[:3]) < 0.1
    bump, _ = _linked(rubber.inputs["Normal"])
    assert bump.type == "BUMP"
    tex, _ = _linked(bump.inputs["Height"])
    assert tex.type == "TEX_IMAGE" and tex.image.name == "Tread Height"
    mix, socket = _linked(common.bsdf_of(bpy.data.materials["Backdrop"]).inputs["Base Color"])
    assert mix.type == "MIX" and mix.data_type == "RGBA" and socket == "Result_Color"
    a, b = common.input_socket(mix, "A_Color").default_value, common.input_socket(mix, "B_Color").default_value
    assert np.abs(np.subtract(a, b)).max() > 0.2  # two different colours
    ramp, _ = _linked(common.input_socket(mix, "Factor_Float"))
    assert ramp.type == "VALTORGB" and len(ramp.color_ramp.elements) == 2
    split, socket = _linked(ramp.inputs["Fac"])
    assert split.type == "SEPXYZ" and socket == "Z"
    coords, socket = _linked(split.inputs["Vector"])
    assert coords.type == "TEX_COORD" and socket == "Generated"
    # the glass drop and the tyre are closed (refraction needs it), every object stands on the floor
    for name in ("Drop", "Tyre"):
        mesh = scene.objects[name].data
        edges = np.sort(np.array([e for p in mesh.polygons for e in zip(p.vertices, np.roll(p.vertices, -1))]), 1)
        assert np.all(np.unique(edges, axis=0, return_counts=True)[1] == 2), name
    for name in ("Vase", "Drop", "Tyre"):
        co = np.empty(3 * len(scene.objects[name].data.vertices))
        scene.objects[name].data.vertices.foreach_get("co", co)
        assert co.reshape(-1, 3)[:, 2].min() == pytest.approx(0.0, abs=1e-6), name


def test_foliage(factory):
    bpy = factory
    scene = sample_scenes.build("foliage")
    leaf_mat = bpy.data.materials["Leaf"]
    bsdf = common.bsdf_of(leaf_mat)
    tex, socket = _linked(bsdf.inputs["Alpha"])
    assert tex.type == "TEX_IMAGE" and socket == "Alpha"
    assert _image_into(leaf_mat, "Base Color") == tex.image  # colour and alpha from one image
    assert _image_into(bpy.data.materials["Ground"], "Base Color").name == "Grass and Soil"
    leaves = scene.objects["Leaves"].data
    assert len(leaves.polygons) == foliage.LEAF_COUNT and all(p.loop_total == 4 for p in leaves.polygons)
    px = np.empty(tex.image.size[0] * tex.image.size[1] * 4, dtype=np.float32)
    tex.image.pixels.foreach_get(px)
    alpha = px[3::4]
    assert 0.2 < (alpha > 0.5).mean() < 0.7 and (alpha == 0).mean() > 0.2  # a leaf shape, cut out
    suns = [o for o in scene.objects if o.type == "LIGHT"]
    assert len(suns) == 1 and suns[0].data.type == "SUN"
    assert -np.array(suns[0].matrix_world)[2, 2] < -0.5  # shining down
    assert scene.cycles.transparent_max_bounces >= 64
    bg = next(n for n in scene.world.node_tree.nodes if n.type == "BACKGROUND")
    assert not bg.inputs["Color"].is_linked and bg.inputs["Color"].default_value[2] > 0.5  # sky blue


def test_foliage_leaf_count(factory):
    scene = foliage.build(leaves=10)
    assert len(scene.objects["Leaves"].data.polygons) == 10


# --- the numpy generators -------------------------------------------------------------

def test_textures_tile_and_range():
    noise = textures.value_noise(64, 96, (4, 6), seed=1, octaves=3)
    assert noise.shape == (64, 96) and 0 <= noise.min() and noise.max() <= 1
    # periodic: the step across the wrap is like a step inside the image
    inner = np.abs(np.diff(noise, axis=1)).max()
    assert np.abs(noise[:, 0] - noise[:, -1]).max() <= 1.5 * inner
    assert np.array_equal(noise, textures.value_noise(64, 96, (4, 6), seed=1, octaves=3))
    for pixels in (*textures.wood_planks(128), *textures.bricks(128), textures.rug(64, 96), textures.leaf(64),
                   textures.tread(64), textures.brushed_roughness(64), textures.ground(64)):
        assert pixels.dtype == np.float32 and pixels.ndim == 3 and pixels.shape[2] == 4
        assert 0 <= pixels.min() and pixels.max() <= 1 and pixels[..., :3].std() > 0.01


def test_normal_map_encodes_unit_normals_facing_out():
    height = textures.value_noise(32, 32, (4, 4), seed=2)
    n = textures.normal_map(height, strength=4.0)[..., :3] * 2 - 1
    assert np.allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-5) and n[..., 2].min() > 0
    # a slope rising along +u tilts the normal toward -u (OpenGL / Blender convention)
    ramp = np.tile(np.sin(np.linspace(0, 2 * np.pi, 32, endpoint=False)), (32, 1))
    n = textures.normal_map(ramp, strength=4.0)[..., :3] * 2 - 1
    assert n[16, 1, 0] < 0 and abs(n[16, 1, 1]) < 1e-6


def test_srgb_encode():
    assert textures.srgb_encode([0.0, 0.0031308, 0.214, 1.0]) == pytest.approx([0.0, 0.04045, 0.5, 1.0], abs=2e-3)


def _tube_centre(points):
    """The point of a unit torus' core circle nearest the points (a torus of major radius 1)."""
    xy = points.mean(axis=0)[:2]
    return np.r_[xy / np.linalg.norm(xy), 0.0]


def _box_centre(points):
    return np.array([0.5, 1.0, 1.5])


def _axis_centre(points):
    return np.array([0.0, 0.0, 0.5])


@pytest.mark.parametrize("shape,inside", [
    (shapes.torus(1.0, 0.3, 16, 8), _tube_centre),
    (shapes.revolve([(0.0, 0.0), (0.5, 0.0), (0.5, 1.0), (0.0, 1.0)], 12), _axis_centre),
    (shapes.box((0, 0, 0), (1, 2, 3)), _box_centre),
])
def test_shapes_outward_and_uv_per_corner(shape, inside):
    assert shape.uv.shape == (sum(len(f) for f in shape.faces), 2)
    used = np.unique(np.concatenate([np.asarray(f) for f in shape.faces]))
    assert np.array_equal(used, np.arange(len(shape.verts)))  # no loose vertex
    for face in shape.faces:
        p = shape.verts[list(face)]
        normal = np.cross(p[1] - p[0], p[2] - p[0])
        assert np.linalg.norm(normal) > 1e-9  # no degenerate corner (poles collapse to triangles)
        assert np.dot(normal, p.mean(axis=0) - inside(p)) > 0


def test_revolve_closes_its_ends_with_triangles():
    cap = shapes.revolve([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)], 8)
    assert sorted({len(f) for f in cap.faces}) == [3, 4]
    assert sum(len(f) == 3 for f in cap.faces) == 8 and len(cap.verts) == 1 + 8 + 8
