"""Depsgraph -> SceneModel export, run inside headless Blender (``bpy``).

Each test starts from an empty factory file (the ``factory`` fixture) and keeps its scene
tiny: the machine running these has two shared cores.
"""
import math

import numpy as np
import pytest

from ilv_engine.blender import export
from ilv_engine.scene import AREA, ELLIPSE, POINT, RECTANGLE, SPOT, SUN, SceneModel


# --------------------------------------------------------------------------- helpers

def _export(bpy, camera=True):
    return export.export_scene(bpy.context.evaluated_depsgraph_get(), camera=camera)


def _cube(bpy, **kw):
    bpy.ops.mesh.primitive_cube_add(**kw)
    return bpy.context.object


def _material(bpy, name, shader_idname=None, **inputs):
    """A material whose Material Output Surface is fed by a new ``shader_idname`` node."""
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):  # 5.0 always uses (and deprecates) use_nodes
        mat.use_nodes = True
    tree = mat.node_tree
    if shader_idname is None:
        node = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    else:
        for n in [n for n in tree.nodes if n.type != "OUTPUT_MATERIAL"]:
            tree.nodes.remove(n)
        node = tree.nodes.new(shader_idname)
        out = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
        tree.links.new(node.outputs[0], out.inputs["Surface"])
    for key, value in inputs.items():
        node.inputs[key].default_value = value
    return mat, node


def _row(model, name):
    m = model.materials
    i = m.names.index(name)
    return dict(base_color=m.base_color[i], emission=m.emission[i], roughness=m.roughness[i],
                metallic=m.metallic[i], specular=m.specular[i], transmission=m.transmission[i],
                ior=m.ior[i])


def _geometric_normals(tris):
    return np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])


def _world_matrix(obj):
    return np.array(obj.matrix_world, np.float64)


# --------------------------------------------------------------------------- geometry

def test_cube_has_twelve_triangles_and_default_material(factory):
    bpy = factory
    _cube(bpy)
    model = _export(bpy)
    assert isinstance(model, SceneModel)
    assert model.triangle_count == 12
    assert model.triangles.dtype == np.float32 and model.triangles.shape == (12, 3, 3)
    assert model.normals.shape == (12, 3, 3)
    assert model.materials.names == ["Default"]
    np.testing.assert_allclose(model.materials.base_color[0], [0.8, 0.8, 0.8], atol=1e-6)
    assert model.materials.specular[0] == 0 and model.materials.metallic[0] == 0
    assert (model.material_index == 0).all() and (model.object_index == 0).all()
    assert model.object_names == ["Cube"]
    assert not any("Material" in m for m in model.messages)


def test_world_transform_positions_and_normals(factory):
    bpy = factory
    obj = _cube(bpy, location=(1.0, -2.0, 3.0), rotation=(0.3, -0.4, 1.1))
    obj.scale = (2.0, 0.5, 1.5)
    bpy.context.view_layer.update()
    local = np.array([v.co for v in obj.data.vertices])
    model = _export(bpy)
    m = _world_matrix(obj)
    expected = local @ m[:3, :3].T + m[:3, 3]
    pts = model.triangles.reshape(-1, 3)
    # every exported corner is a transformed vertex, and every vertex is used
    d = np.linalg.norm(pts[:, None, :] - expected[None, :, :], axis=2)
    assert d.min(axis=1).max() < 1e-5
    assert d.min(axis=0).max() < 1e-5
    # flat cube: corner normals equal the (outward) geometric normal, unit length
    ng = _geometric_normals(model.triangles)
    ng /= np.linalg.norm(ng, axis=1, keepdims=True)
    np.testing.assert_allclose(np.linalg.norm(model.normals, axis=2), 1.0, atol=1e-5)
    np.testing.assert_allclose(model.normals, np.repeat(ng[:, None], 3, axis=1), atol=1e-5)
    centre = model.triangles.mean(axis=1) - m[:3, 3]
    assert (np.einsum("ij,ij->i", centre, ng) > 0).all()


def test_negative_scale_keeps_winding_and_normals_outward(factory):
    bpy = factory
    _cube(bpy).scale = (-1.0, 1.0, 1.0)
    model = _export(bpy)
    ng = _geometric_normals(model.triangles)
    centre = model.triangles.mean(axis=1)
    assert (np.einsum("ij,ij->i", centre, ng) > 0).all()
    assert (np.einsum("ij,ij->i", centre, model.normals[:, 0]) > 0).all()


def test_modifiers_are_applied_and_original_untouched(factory):
    bpy = factory
    obj = _cube(bpy)
    mod = obj.modifiers.new("Subd", "SUBSURF")
    mod.levels = 1
    model = _export(bpy)
    assert model.triangle_count == 48  # 6 faces x 4 quads x 2
    assert len(obj.data.vertices) == 8
    mod.levels = 2
    assert _export(bpy).triangle_count == 192


def test_linked_duplicates_share_one_mesh(factory):
    bpy = factory
    a = _cube(bpy, location=(0.0, 0.0, 0.0))
    b = bpy.data.objects.new("Twin", a.data)
    b.location = (5.0, 0.0, 0.0)
    bpy.context.scene.collection.objects.link(b)
    model = _export(bpy)
    assert model.triangle_count == 24
    assert sorted(model.object_names) == ["Cube", "Twin"]
    for i, name in enumerate(model.object_names):
        centre = model.triangles[model.object_index == i].reshape(-1, 3).mean(axis=0)
        np.testing.assert_allclose(centre, [5.0 if name == "Twin" else 0.0, 0, 0], atol=1e-5)


def test_collection_instances(factory):
    bpy = factory
    src = bpy.data.objects.new("Src", bpy.data.meshes.new("Tri"))
    src.data.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    src.location = (0.0, 0.0, 1.0)
    coll = bpy.data.collections.new("Source")
    coll.objects.link(src)  # only reachable through the instances
    scene = bpy.context.scene
    for i, x in enumerate((10.0, 20.0, 30.0)):
        empty = bpy.data.objects.new(f"Inst{i}", None)
        empty.instance_type = "COLLECTION"
        empty.instance_collection = coll
        empty.location = (x, 0.0, 0.0)
        empty.scale = (2.0, 2.0, 2.0)
        scene.collection.objects.link(empty)
    model = _export(bpy)
    assert model.triangle_count == 3 and len(model.object_names) == 3
    firsts = sorted(model.triangles[:, 0].tolist())
    np.testing.assert_allclose(firsts, [[10, 0, 2], [20, 0, 2], [30, 0, 2]], atol=1e-5)
    np.testing.assert_allclose(model.triangles[:, 1] - model.triangles[:, 0], [[2, 0, 0]] * 3, atol=1e-5)
    np.testing.assert_allclose(model.normals, np.tile([0, 0, 1.0], (3, 3, 1)), atol=1e-5)


def test_geometry_nodes_instances(factory):
    bpy = factory
    bpy.ops.mesh.primitive_plane_add()
    obj = bpy.context.object
    tree = bpy.data.node_groups.new("Scatter", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    tree.nodes.new("NodeGroupInput")
    out = tree.nodes.new("NodeGroupOutput")
    line = tree.nodes.new("GeometryNodeMeshLine")
    line.inputs["Count"].default_value = 4
    cube = tree.nodes.new("GeometryNodeMeshCube")
    iop = tree.nodes.new("GeometryNodeInstanceOnPoints")
    tree.links.new(line.outputs[0], iop.inputs["Points"])
    tree.links.new(cube.outputs[0], iop.inputs["Instance"])
    tree.links.new(iop.outputs[0], out.inputs[0])
    obj.modifiers.new("GN", "NODES").node_group = tree
    model = _export(bpy)
    assert model.triangle_count == 4 * 12


def test_smooth_and_flat_normals(factory):
    bpy = factory
    bpy.ops.mesh.primitive_uv_sphere_add(segments=16, ring_count=8, radius=2.0, location=(1.0, 1.0, 1.0))
    sphere = bpy.context.object
    sphere.data.polygons.foreach_set("use_smooth", np.ones(len(sphere.data.polygons), bool))
    sphere.data.update()
    model = _export(bpy)
    radial = model.triangles - np.array([1.0, 1.0, 1.0], np.float32)
    radial /= np.linalg.norm(radial, axis=2, keepdims=True)
    assert np.einsum("tcj,tcj->tc", model.normals, radial).min() > 0.98

    sphere.data.polygons.foreach_set("use_smooth", np.zeros(len(sphere.data.polygons), bool))
    sphere.data.update()
    model = _export(bpy)
    n = model.normals
    np.testing.assert_allclose(n[:, 1], n[:, 0], atol=1e-5)
    np.testing.assert_allclose(n[:, 2], n[:, 0], atol=1e-5)
    assert np.einsum("tj,tj->t", n[:, 0], radial.mean(axis=1)).min() > 0.9


def test_custom_split_normals(factory):
    bpy = factory
    bpy.ops.mesh.primitive_plane_add(location=(0.0, 0.0, 1.0))
    mesh = bpy.context.object.data
    custom = np.tile([0.0, 0.6, 0.8], (len(mesh.loops), 1))
    mesh.normals_split_custom_set(custom.tolist())
    model = _export(bpy)
    assert model.triangle_count == 2
    np.testing.assert_allclose(model.normals.reshape(-1, 3), np.tile([0.0, 0.6, 0.8], (6, 1)), atol=1e-3)


def test_nan_vertices_and_zero_area_faces_are_dropped(factory):
    bpy = factory
    mesh = bpy.data.meshes.new("Bad")
    verts = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (2, 0, 0), (float("nan"), 0, 0), (3, 0, 0)]
    mesh.from_pydata(verts, [], [(0, 1, 2), (0, 1, 3), (0, 4, 2), (1, 2, 5)])  # good, flat, NaN, good
    obj = bpy.data.objects.new("Bad", mesh)
    bpy.context.scene.collection.objects.link(obj)
    model = _export(bpy)
    assert model.triangle_count == 2
    assert np.isfinite(model.triangles).all() and np.isfinite(model.normals).all()
    assert len(model.material_index) == len(model.object_index) == 2
    dropped = [m for m in model.messages if m.startswith("Dropped")]
    assert len(dropped) == 1 and "1 triangle(s) with non-finite" in dropped[0] and "1 zero-area" in dropped[0]


def test_empty_scene_and_no_camera(factory):
    bpy = factory
    model = _export(bpy)
    assert model.triangle_count == 0 and model.triangles.shape == (0, 3, 3)
    assert "Scene has no renderable geometry" in model.messages
    assert "Scene has no camera" in model.messages
    assert model.camera is None
    np.testing.assert_array_equal(model.world, [0, 0, 0])
    assert "Scene has no camera" not in _export(bpy, camera=False).messages


def test_export_leaves_bpy_data_unchanged(factory):
    bpy = factory
    obj = _cube(bpy, location=(0.5, 0.0, 0.0))
    obj.modifiers.new("Subd", "SUBSURF").levels = 1
    twin = bpy.data.objects.new("Twin", obj.data)
    bpy.context.scene.collection.objects.link(twin)
    mat, _ = _material(bpy, "Mix", "ShaderNodeMixShader")
    obj.data.materials.append(mat)
    bpy.ops.object.light_add(type="AREA")
    counts = {k: len(getattr(bpy.data, k)) for k in ("meshes", "objects", "materials", "lights",
                                                     "node_groups", "images", "worlds", "cameras")}
    co = np.array([v.co for v in obj.data.vertices])
    nodes = len(mat.node_tree.nodes)
    for _ in range(2):
        _export(bpy)
    assert counts == {k: len(getattr(bpy.data, k)) for k in counts}
    np.testing.assert_array_equal(co, np.array([v.co for v in obj.data.vertices]))
    assert len(obj.modifiers) == 1 and len(mat.node_tree.nodes) == nodes


def test_failing_object_is_skipped_with_message():
    """A fake object whose ``to_mesh`` raises: skipped with one message, ``to_mesh_clear`` still called."""
    cleared = []

    class _Data:
        def as_pointer(self):
            return 1

    class _Obj:
        type, name, data, material_slots = "MESH", "Broken", _Data(), []
        original = property(lambda self: self)

        def as_pointer(self):
            return 2

        def to_mesh(self):
            raise RuntimeError("boom")

        def to_mesh_clear(self):
            cleared.append(True)

    class _Inst:
        show_self, is_instance, parent, object = True, False, None, _Obj()
        matrix_world = np.eye(4)

    ex = export._Exporter(depsgraph=None)
    ex.visit(_Inst())
    ex.visit(_Inst())  # a second instance of the same geometry is not re-tried
    ex.finish_geometry()
    assert cleared == [True]
    assert [m for m in ex.model.messages if "Broken" in m] == ["Object 'Broken' skipped: RuntimeError: boom"]
    assert ex.model.triangle_count == 0


# --------------------------------------------------------------------------- materials

def test_material_reduction_per_node_type(factory):
    bpy = factory
    specs = {
        "Principled": (None, {"Base Color": (0.2, 0.4, 0.6, 1), "Roughness": 0.3, "Metallic": 0.7,
                              "Specular IOR Level": 0.25, "Transmission Weight": 0.4, "IOR": 1.33,
                              "Emission Color": (1, 0.5, 0.25, 1), "Emission Strength": 2.0}),
        "Diffuse": ("ShaderNodeBsdfDiffuse", {"Color": (0.1, 0.2, 0.3, 1)}),
        "Glossy": ("ShaderNodeBsdfAnisotropic", {"Color": (0.9, 0.8, 0.7, 1), "Roughness": 0.2}),
        "Glass": ("ShaderNodeBsdfGlass", {"Color": (0.95, 1, 0.9, 1), "Roughness": 0.05, "IOR": 1.45}),
        "Refraction": ("ShaderNodeBsdfRefraction", {"Color": (1, 1, 1, 1), "Roughness": 0.1, "IOR": 1.6}),
        "Emission": ("ShaderNodeEmission", {"Color": (1, 0.5, 0, 1), "Strength": 4.0}),
        "Background": ("ShaderNodeBackground", {"Color": (0, 1, 0, 1), "Strength": 3.0}),
    }
    obj = _cube(bpy)
    for name, (idname, inputs) in specs.items():
        obj.data.materials.append(_material(bpy, name, idname, **inputs)[0])
    obj.data.polygons.foreach_set("material_index", np.arange(6, dtype=np.int32) % len(specs))
    obj.data.update()
    model = _export(bpy)
    assert not [m for m in model.messages if m.startswith("Material")]
    assert sorted(model.materials.names) == sorted(specs)
    close = np.testing.assert_allclose
    p = _row(model, "Principled")
    close(p["base_color"], [0.2, 0.4, 0.6], atol=1e-6)
    close([p["roughness"], p["metallic"], p["specular"], p["transmission"], p["ior"]],
          [0.3, 0.7, 0.25, 0.4, 1.33], atol=1e-6)
    close(p["emission"], [2.0, 1.0, 0.5], atol=1e-6)
    d = _row(model, "Diffuse")
    close(d["base_color"], [0.1, 0.2, 0.3], atol=1e-6)
    assert d["specular"] == 0 and d["metallic"] == 0 and d["transmission"] == 0
    g = _row(model, "Glossy")
    close(g["base_color"], [0.9, 0.8, 0.7], atol=1e-6)
    assert g["metallic"] == 1 and g["roughness"] == pytest.approx(0.2)
    for name, rough, ior in (("Glass", 0.05, 1.45), ("Refraction", 0.1, 1.6)):
        r = _row(model, name)
        assert r["transmission"] == 1 and r["metallic"] == 0
        assert r["roughness"] == pytest.approx(rough) and r["ior"] == pytest.approx(ior)
    e = _row(model, "Emission")
    close(e["emission"], [4.0, 2.0, 0.0], atol=1e-6)
    close(e["base_color"], [0, 0, 0])
    assert e["specular"] == 0
    b = _row(model, "Background")
    close(b["emission"], [0.0, 3.0, 0.0], atol=1e-6)
    close(b["base_color"], [0, 0, 0])
    # per-face material indices map to the right rows (faces 0..5 -> first six slots)
    names = [model.materials.names[i] for i in model.material_index]
    assert set(names) == set(list(specs)[:6])


def test_unsupported_materials_fall_back_with_one_warning_each(factory):
    bpy = factory
    mix, _ = _material(bpy, "Mixed", "ShaderNodeMixShader")
    mix.diffuse_color = (0.1, 0.6, 0.3, 1.0)
    tex, node = _material(bpy, "Textured", None)
    tex.diffuse_color = (0.5, 0.25, 0.125, 1.0)
    noise = tex.node_tree.nodes.new("ShaderNodeTexNoise")
    tex.node_tree.links.new(noise.outputs["Color"], node.inputs["Base Color"])
    toon, _ = _material(bpy, "Toon", "ShaderNodeBsdfToon")
    a, b = _cube(bpy), _cube(bpy, location=(3, 0, 0))
    for obj in (a, b):  # the same materials on two objects and several faces
        for mat in (mix, tex, toon):
            obj.data.materials.append(mat)
    a.data.polygons.foreach_set("material_index", np.arange(6, dtype=np.int32) % 3)
    a.data.update()
    model = _export(bpy)
    warnings = [m for m in model.messages if m.startswith("Material")]
    assert len(warnings) == 3
    assert sum("'Mixed'" in w and "Mix Shader" in w for w in warnings) == 1
    assert sum("'Textured'" in w and "Base Color" in w for w in warnings) == 1
    assert sum("'Toon'" in w for w in warnings) == 1
    assert sorted(model.materials.names) == ["Mixed", "Textured", "Toon"]
    m = _row(model, "Mixed")
    np.testing.assert_allclose(m["base_color"], [0.1, 0.6, 0.3], atol=1e-6)
    assert m["specular"] == 0 and m["metallic"] == 0
    np.testing.assert_allclose(_row(model, "Textured")["base_color"], [0.5, 0.25, 0.125], atol=1e-6)


def test_objects_without_material_or_empty_slot_share_default(factory):
    bpy = factory
    a = _cube(bpy)
    b = _cube(bpy, location=(3, 0, 0))
    b.data.materials.append(None)  # an empty slot
    c = _cube(bpy, location=(6, 0, 0))
    red, _ = _material(bpy, "Red", "ShaderNodeBsdfDiffuse", Color=(1, 0, 0, 1))
    c.data.materials.append(red)
    model = _export(bpy)
    assert sorted(model.materials.names) == ["Default", "Red"]
    default = model.materials.names.index("Default")
    for obj in (a, b):
        i = model.object_names.index(obj.name)
        assert (model.material_index[model.object_index == i] == default).all()


def test_object_linked_material_slots_on_shared_mesh(factory):
    bpy = factory
    red, _ = _material(bpy, "Red", "ShaderNodeBsdfDiffuse", Color=(1, 0, 0, 1))
    blue, _ = _material(bpy, "Blue", "ShaderNodeBsdfDiffuse", Color=(0, 0, 1, 1))
    a = _cube(bpy)
    a.data.materials.append(red)
    b = bpy.data.objects.new("Twin", a.data)
    bpy.context.scene.collection.objects.link(b)
    b.material_slots[0].link = "OBJECT"
    b.material_slots[0].material = blue
    model = _export(bpy)
    assert model.triangle_count == 24
    for obj, name in ((a, "Red"), (b, "Blue")):
        i = model.object_names.index(obj.name)
        rows = set(model.material_index[model.object_index == i].tolist())
        assert rows == {model.materials.names.index(name)}


def test_clamps_non_finite_and_out_of_range_values(factory):
    bpy = factory
    mat, _ = _material(bpy, "Wild", None, **{"Roughness": 7.0, "Metallic": -3.0, "IOR": 0.2,
                                            "Base Color": (2.0, -1.0, 0.5, 1.0)})
    mat.node_tree.nodes["Principled BSDF"].inputs["Specular IOR Level"].default_value = float("nan")
    obj = _cube(bpy)
    obj.data.materials.append(mat)
    r = _row(_export(bpy), "Wild")
    assert r["roughness"] == 1.0 and r["metallic"] == 0.0 and r["ior"] >= 1.0
    assert r["specular"] == pytest.approx(0.5)
    np.testing.assert_allclose(r["base_color"], [1.0, 0.0, 0.5])


# --------------------------------------------------------------------------- lights and world

def _light(bpy, kind, name, location=(0, 0, 0), rotation=(0, 0, 0), scale=(1, 1, 1), **props):
    data = bpy.data.lights.new(name, kind)
    for key, value in props.items():
        setattr(data, key, value)
    obj = bpy.data.objects.new(name, data)
    obj.location, obj.rotation_euler, obj.scale = location, rotation, scale
    bpy.context.scene.collection.objects.link(obj)
    return obj


def test_lights(factory):
    bpy = factory
    _light(bpy, "POINT", "Point", location=(1, 2, 3), energy=100.0, color=(1, 0.5, 0.25),
           shadow_soft_size=0.3)
    spot = _light(bpy, "SPOT", "Spot", location=(0, 0, 5), rotation=(math.pi / 2, 0, 0), energy=50.0,
                  spot_size=math.radians(60), spot_blend=0.4, shadow_soft_size=0.1)
    _light(bpy, "AREA", "Rect", scale=(2.0, -3.0, 1.0), energy=20.0, shape="RECTANGLE", size=0.5, size_y=0.25)
    _light(bpy, "AREA", "Square", energy=20.0, shape="SQUARE", size=0.5, size_y=9.0)
    _light(bpy, "AREA", "Disk", scale=(2.0, 2.0, 1.0), energy=20.0, shape="DISK", size=1.0)
    _light(bpy, "SUN", "Sun", rotation=(0.2, 0.3, 0), energy=3.0, angle=math.radians(1.0))
    _light(bpy, "POINT", "Off", energy=0.0)
    _light(bpy, "POINT", "Negative", energy=-5.0)
    model = _export(bpy)
    L = model.lights
    assert sorted(L.names) == ["Disk", "Point", "Rect", "Spot", "Square", "Sun"]
    i = {n: k for k, n in enumerate(L.names)}
    p = i["Point"]
    assert L.kind[p] == POINT
    np.testing.assert_allclose(L.position[p], [1, 2, 3])
    np.testing.assert_allclose(L.power[p], [100, 50, 25])
    assert L.radius[p] == pytest.approx(0.3)
    s = i["Spot"]
    assert L.kind[s] == SPOT
    assert L.spot_size[s] == pytest.approx(math.radians(60)) and L.spot_blend[s] == pytest.approx(0.4)
    assert L.radius[s] == pytest.approx(0.1)
    m = np.array(spot.matrix_world)
    np.testing.assert_allclose(L.direction[s], -m[:3, 2], atol=1e-6)  # rotated 90 deg about X: -Z -> +Y
    np.testing.assert_allclose(L.direction[s], [0, 1, 0], atol=1e-6)
    r = i["Rect"]
    assert L.kind[r] == AREA and L.shape[r] == RECTANGLE
    assert L.size_u[r] == pytest.approx(1.0) and L.size_v[r] == pytest.approx(0.75)
    np.testing.assert_allclose(np.linalg.norm(L.axis_u[r]), 1.0, atol=1e-6)
    np.testing.assert_allclose(L.axis_v[r], [0, -1, 0], atol=1e-6)
    q = i["Square"]
    assert L.shape[q] == RECTANGLE and L.size_u[q] == pytest.approx(0.5) and L.size_v[q] == pytest.approx(0.5)
    d = i["Disk"]
    assert L.shape[d] == ELLIPSE and L.size_u[d] == pytest.approx(2.0) and L.size_v[d] == pytest.approx(2.0)
    u = i["Sun"]
    assert L.kind[u] == SUN and L.angle[u] == pytest.approx(math.radians(1.0))
    np.testing.assert_allclose(L.power[u], [3, 3, 3])
    assert np.linalg.norm(L.direction[u]) == pytest.approx(1.0)


def test_instanced_light(factory):
    bpy = factory
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", "POINT"))
    lamp.location = (0, 0, 1)
    coll = bpy.data.collections.new("Lamps")
    coll.objects.link(lamp)
    for x in (1.0, 2.0):
        empty = bpy.data.objects.new(f"E{x}", None)
        empty.instance_type, empty.instance_collection, empty.location = "COLLECTION", coll, (x, 0, 0)
        bpy.context.scene.collection.objects.link(empty)
    L = _export(bpy).lights
    assert len(L) == 2
    np.testing.assert_allclose(sorted(L.position.tolist()), [[1, 0, 1], [2, 0, 1]], atol=1e-6)


def test_world(factory):
    bpy = factory
    scene = bpy.context.scene
    assert scene.world is None
    np.testing.assert_array_equal(_export(bpy).world, [0, 0, 0])

    world = bpy.data.worlds.new("Sky")
    scene.world = world
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    bg = next(n for n in world.node_tree.nodes if n.type == "BACKGROUND")
    bg.inputs["Color"].default_value = (0.2, 0.4, 0.8, 1.0)
    bg.inputs["Strength"].default_value = 2.5
    model = _export(bpy)
    assert model.world.dtype == np.float32
    np.testing.assert_allclose(model.world, [0.5, 1.0, 2.0], atol=1e-6)
    assert not [m for m in model.messages if m.startswith("World")]

    world.color = (0.1, 0.2, 0.3)
    noise = world.node_tree.nodes.new("ShaderNodeTexNoise")  # (a Sky Texture gives a sky map now)
    world.node_tree.links.new(noise.outputs["Color"], bg.inputs["Color"])
    model = _export(bpy)
    np.testing.assert_allclose(model.world, [0.1, 0.2, 0.3], atol=1e-6)
    assert len([m for m in model.messages if m.startswith("World")]) == 1


# --------------------------------------------------------------------------- camera

def _camera_scene(bpy, ortho):
    from mathutils import Vector

    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 320, 180
    scene.render.resolution_percentage = 50
    data = bpy.data.cameras.new("Cam")
    if ortho:
        data.type, data.ortho_scale = "ORTHO", 7.0
    else:
        data.lens, data.shift_x, data.shift_y = 35.0, 0.15, -0.1
    cam = bpy.data.objects.new("Cam", data)
    cam.location = (6.0, -7.0, 4.0)
    cam.rotation_euler = (1.1, 0.0, 0.8)
    cam.scale = (2.0, 2.0, 2.0)  # renderers ignore a camera's scale
    scene.collection.objects.link(cam)
    scene.camera = cam
    points = [Vector(p) for p in ((0, 0, 0), (1, -1, 0.5), (-2, 1, 1.5), (0.5, 2, -1))]
    return scene, cam, points


@pytest.mark.parametrize("ortho", [False, True])
def test_camera_projection_matches_world_to_camera_view(factory, ortho):
    bpy = factory
    from bpy_extras.object_utils import world_to_camera_view

    scene, cam, points = _camera_scene(bpy, ortho)
    model = _export(bpy)
    c = model.camera
    assert c is not None and c.is_ortho == ortho
    assert (c.width, c.height) == (160, 90)
    np.testing.assert_allclose(c.position, np.array(cam.matrix_world.translation), atol=1e-5)
    for p in points:
        clip = c.projection_matrix @ c.view_matrix @ np.array([p.x, p.y, p.z, 1.0])
        uv = (clip[:2] / clip[3] + 1.0) / 2.0
        ref = world_to_camera_view(scene, cam, p)
        np.testing.assert_allclose(uv, [ref.x, ref.y], atol=1e-5)


def test_panoramic_camera_warns(factory):
    bpy = factory
    scene, cam, _ = _camera_scene(bpy, ortho=False)
    cam.data.type = "PANO"
    model = _export(bpy)
    assert model.camera is not None and not model.camera.is_ortho
    assert len([m for m in model.messages if "panoramic" in m]) == 1


def test_camera_from_view_accepts_mathutils_and_numpy(factory):
    from mathutils import Matrix

    view = Matrix.Translation((0.0, 0.0, -5.0))
    window = Matrix.Diagonal((2.0, 3.0, -1.0, 1.0))
    a = export.camera_from_view(view, window, 640, 480, True)
    b = export.camera_from_view(np.array(view), np.array(window), 640, 480, False)
    np.testing.assert_allclose(a.view_matrix, b.view_matrix)
    np.testing.assert_allclose(a.projection_matrix, np.diag([2.0, 3.0, -1.0, 1.0]))
    assert not a.is_ortho and b.is_ortho and (a.width, a.height) == (640, 480)
    np.testing.assert_allclose(a.position, [0, 0, 5])
