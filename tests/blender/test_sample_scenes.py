"""The sample-scene builders (paper section 5): geometry, lights, materials,
camera, render settings, and a tiny Cycles render of each scene."""
import importlib.util
import math
import os
import subprocess
import sys

import numpy as np
import pytest

import sample_scenes
from sample_scenes import common, cornell_box_1, sphere_flake

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCENE_NAMES = ["cornell_box_1", "cornell_box_2", "sphere_flake_1", "sphere_flake_3"]

EXPECTED_MATERIALS = {
    "cornell_box_1": {"White", "Red", "Green"},
    "cornell_box_2": {"White", "Red", "Green", "Glass"},
    "sphere_flake_1": {"White", "Red", "Green", "Glass"},
    "sphere_flake_3": {"White", "Red", "Green", "Glass"},
}
ROOM_TRIANGLES = {"cornell_box": 5 * 2 + 2 * 10, "sphere_flake": 6 * 2}


def _mesh_triangles(obj):
    """World-space triangles (n, 3, 3) of a mesh object."""
    mesh = obj.data
    mesh.calc_loop_triangles()
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float64)
    mesh.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    idx = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int64)
    mesh.loop_triangles.foreach_get("vertices", idx)
    m = np.array(obj.matrix_world)
    co = co @ m[:3, :3].T + m[:3, 3]
    return co[idx.reshape(-1, 3)]


def _normals(tris):
    return np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])


def _edge_use(obj):
    """The mesh's distinct edges (k, 2) and how many triangles use each."""
    mesh = obj.data
    mesh.calc_loop_triangles()
    idx = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int64)
    mesh.loop_triangles.foreach_get("vertices", idx)
    t = idx.reshape(-1, 3)
    edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    return np.unique(edges, axis=0, return_counts=True)


def _open_edges_on_floor(obj):
    """Every edge used by one face only lies on the floor (z = 0)."""
    uniq, counts = _edge_use(obj)
    mesh = obj.data
    co = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", co)
    z = (np.asarray(obj.matrix_world) @ np.c_[co.reshape(-1, 3), np.ones(len(mesh.vertices))].T)[2]
    open_edges = uniq[counts == 1]
    return len(open_edges) == 4 and np.allclose(z[open_edges], 0.0)


def _is_closed(obj):
    """Every edge of the mesh is shared by exactly two faces."""
    _, counts = _edge_use(obj)
    return bool(np.all(counts == 2))


def _principled(mat):
    nodes = mat.node_tree.nodes
    outs = [n for n in nodes if n.bl_idname == "ShaderNodeOutputMaterial"]
    assert len(outs) == 1
    links = outs[0].inputs["Surface"].links
    assert len(links) == 1
    bsdf = links[0].from_node
    assert bsdf.bl_idname == "ShaderNodeBsdfPrincipled"
    return bsdf


def _render(bpy, scene, tmp_path, size=32, samples=4):
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.cycles.samples = samples
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    path = str(tmp_path / f"{scene.get('ilv_scene_name', 'scene')}.exr")
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True, scene=scene.name)
    img = bpy.data.images.load(path)
    px = np.empty(img.size[0] * img.size[1] * img.channels, dtype=np.float32)
    img.pixels.foreach_get(px)
    return px.reshape(img.size[1], img.size[0], img.channels)[..., :3]


def _camera_view(bpy, scene, point):
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    bpy.context.view_layer.update()
    return world_to_camera_view(scene, scene.camera, Vector(point))


def _centre(obj):
    return _mesh_triangles(obj).reshape(-1, 3).mean(axis=0)


# --- every scene ------------------------------------------------------------

@pytest.mark.parametrize("name", SCENE_NAMES)
def test_builds_with_camera_and_settings(factory, name):
    bpy = factory
    scene = sample_scenes.build(name, resolution=(64, 48))
    assert scene.name == "Scene" and bpy.context.scene == scene
    assert len(bpy.data.scenes) == 1
    assert scene.camera is not None and scene.camera.type == "CAMERA"
    assert scene.camera.data.sensor_fit == "AUTO"
    r = scene.render
    assert (r.resolution_x, r.resolution_y, r.resolution_percentage) == (64, 48, 100)
    assert r.engine == "CYCLES"
    cy = scene.cycles
    assert cy.device == "CPU" and cy.samples == 64
    assert not cy.use_adaptive_sampling and not cy.use_denoising
    assert (cy.max_bounces, cy.diffuse_bounces, cy.glossy_bounces) == (12, 4, 4)
    assert (cy.transmission_bounces, cy.transparent_max_bounces) == (12, 8)
    assert cy.sample_clamp_direct == 0 and cy.sample_clamp_indirect == 0
    assert cy.blur_glossy == 0 and cy.caustics_reflective and cy.caustics_refractive
    assert cy.film_exposure == 1.0  # a linear scale: 1 is "no change"
    assert cy.pixel_filter_type == "BLACKMAN_HARRIS" and cy.filter_width == pytest.approx(1.5)
    assert scene.view_settings.view_transform == "Standard"
    assert scene.view_settings.exposure == 0
    bg = [n for n in scene.world.node_tree.nodes if n.bl_idname == "ShaderNodeBackground"]
    assert len(bg) == 1 and tuple(bg[0].inputs["Color"].default_value)[:3] == (0, 0, 0)
    assert bg[0].outputs["Background"].links[0].to_node.bl_idname == "ShaderNodeOutputWorld"


@pytest.mark.parametrize("name", SCENE_NAMES)
def test_materials(factory, name):
    bpy = factory
    scene = sample_scenes.build(name)
    used = {slot.material.name for obj in scene.objects if obj.type == "MESH"
            for slot in obj.material_slots}
    assert used == EXPECTED_MATERIALS[name]
    for mat_name in used:
        mat = bpy.data.materials[mat_name]
        bsdf = _principled(mat)
        base = tuple(bsdf.inputs["Base Color"].default_value)
        assert tuple(mat.diffuse_color) == pytest.approx(base)
        if mat_name == "Glass":
            assert bsdf.inputs["Transmission Weight"].default_value == 1.0
            assert bsdf.inputs["Roughness"].default_value == 0.0
            assert bsdf.inputs["IOR"].default_value == pytest.approx(1.5)
            assert bsdf.inputs["Specular IOR Level"].default_value == pytest.approx(0.5)
            assert base[:3] == (1.0, 1.0, 1.0)
        else:  # pure Lambertian
            assert bsdf.inputs["Specular IOR Level"].default_value == 0.0
            assert bsdf.inputs["Metallic"].default_value == 0.0
            assert bsdf.inputs["Transmission Weight"].default_value == 0.0
            assert bsdf.inputs["Emission Strength"].default_value == 0.0
    assert bpy.data.materials["Red"].diffuse_color[:3] == pytest.approx((0.63, 0.065, 0.05))


@pytest.mark.parametrize("name", SCENE_NAMES)
def test_red_wall_left_green_wall_right(factory, name):
    bpy = factory
    scene = sample_scenes.build(name)
    red = [o for o in scene.objects if o.type == "MESH" and o.material_slots[0].material.name == "Red"]
    green = [o for o in scene.objects if o.type == "MESH" and o.material_slots[0].material.name == "Green"]
    assert len(red) == 1 and len(green) == 1
    r = _camera_view(bpy, scene, _centre(red[0]))
    g = _camera_view(bpy, scene, _centre(green[0]))
    assert r.z > 0 and g.z > 0  # in front of the camera
    assert r.x < 0.5 < g.x


@pytest.mark.parametrize("name", SCENE_NAMES)
def test_room_faces_inward(factory, name):
    scene = sample_scenes.build(name)
    walls = [o for o in scene.objects if o.type == "MESH" and o.name not in
             ("Short Block", "Tall Block", "Sphere Flake")]
    assert len(walls) == (5 if name.startswith("cornell") else 6)
    tris = np.concatenate([_mesh_triangles(o) for o in walls])
    centre = tris.reshape(-1, 3).mean(axis=0)
    to_centre = centre - tris.mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", _normals(tris), to_centre) > 0)


@pytest.mark.parametrize("name", SCENE_NAMES)
def test_tiny_cycles_render(factory, name, tmp_path):
    bpy = factory
    scene = sample_scenes.build(name)
    img = _render(bpy, scene, tmp_path, size=32, samples=4)
    assert img.shape == (32, 32, 3)
    assert np.all(np.isfinite(img))
    assert img.mean() > 0.02
    assert (img.sum(axis=-1) > 0).mean() > 0.5


# --- Cornell boxes ----------------------------------------------------------

def test_cornell_mapping_is_a_rotation():
    m = cornell_box_1.to_blender(np.eye(3), scale=1.0)  # rows: images of the axes
    assert np.linalg.det(m) == pytest.approx(1.0)
    assert cornell_box_1.to_blender((552.8, 548.8, 559.2)) == pytest.approx((-5.528, 5.592, 5.488))


@pytest.mark.parametrize("name", ["cornell_box_1", "cornell_box_2"])
def test_cornell_geometry_light_camera(factory, name):
    bpy = factory
    scene = sample_scenes.build(name)
    meshes = [o for o in scene.objects if o.type == "MESH"]
    assert {o.name for o in meshes} == {"Floor", "Ceiling", "Back Wall", "Left Wall", "Right Wall",
                                        "Short Block", "Tall Block"}
    assert sum(common.triangle_count(o) for o in meshes) == ROOM_TRIANGLES["cornell_box"]
    floor = _mesh_triangles(scene.objects["Floor"])
    ceiling = _mesh_triangles(scene.objects["Ceiling"])
    assert np.allclose(floor[..., 2], 0.0) and np.allclose(ceiling[..., 2], 5.488)
    # the blocks are open only at the bottom (the floor closes them), stand on the floor,
    # and their faces point outward
    for block, height in (("Short Block", 1.65), ("Tall Block", 3.30)):
        obj = scene.objects[block]
        assert not _is_closed(obj) and _open_edges_on_floor(obj)
        tris = _mesh_triangles(obj)
        assert tris[..., 2].min() == pytest.approx(0.0) and tris[..., 2].max() == pytest.approx(height)
        outward = tris.mean(axis=1) - tris.reshape(-1, 3).mean(axis=0)
        assert np.all(np.einsum("ij,ij->i", _normals(tris), outward) > 0)
    expected_tall = "Glass" if name == "cornell_box_2" else "White"
    assert scene.objects["Tall Block"].material_slots[0].material.name == expected_tall
    assert scene.objects["Short Block"].material_slots[0].material.name == "White"
    # one spherical (point) light of radius 0.4 m, 0.5 m under the ceiling's centre
    lights = [o for o in scene.objects if o.type == "LIGHT"]
    assert len(lights) == 1 and lights[0].data.type == "POINT"
    assert lights[0].data.shadow_soft_size == pytest.approx(0.4)
    assert lights[0].data.energy == pytest.approx(cornell_box_1.LIGHT_POWER)
    assert tuple(lights[0].location) == pytest.approx((-2.78, 2.796, 4.988), abs=1e-5)
    # camera: Cornell (278, 273, -800) looking +z, up +y, 39.3 degrees
    cam = scene.camera
    assert tuple(cam.location) == pytest.approx((-2.78, -8.0, 2.73), abs=1e-5)
    m = np.array(cam.matrix_world)
    assert -m[:3, 2] == pytest.approx((0.0, 1.0, 0.0), abs=1e-6)  # view direction
    assert m[:3, 1] == pytest.approx((0.0, 0.0, 1.0), abs=1e-6)  # up
    assert math.degrees(cam.data.angle) == pytest.approx(39.3, abs=1e-4)
    # the whole box is in view
    for corner in floor.reshape(-1, 3):
        v = _camera_view(bpy, scene, corner)
        assert 0 <= v.x <= 1 and 0 <= v.y <= 1 and v.z > 0


# --- sphere flakes ----------------------------------------------------------

@pytest.mark.parametrize("level,count", [(0, 1), (1, 10), (2, 91), (3, 820), (4, 7381), (5, 66430)])
def test_flake_sphere_counts(level, count):
    centres, radii = sphere_flake.flake_spheres(level)
    assert len(centres) == len(radii) == count == sphere_flake.sphere_count(level)
    assert radii[0] == 0.5 and tuple(centres[0]) == (0, 0, 0)
    assert radii.min() == pytest.approx(0.5 / 3 ** level)
    assert (centres[:, 2] - radii).min() >= -0.5 - 1e-12  # nothing below the floor


def test_flake_children_touch_parents_without_overlaps():
    centres, radii = sphere_flake.flake_spheres(2)
    # level-1 children: radius 1/6 at distance 4r/3 = 2/3 from the root
    assert np.linalg.norm(centres[1:10], axis=1) == pytest.approx(np.full(9, 2.0 / 3.0))
    gap = np.linalg.norm(centres[:, None] - centres[None], axis=-1) - (radii[:, None] + radii[None])
    np.fill_diagonal(gap, 1.0)
    assert gap.min() > -1e-9  # no two spheres overlap
    assert int((np.abs(gap) < 1e-9).sum()) // 2 == 90  # each non-root sphere touches its parent
    # the 9 directions: 6 on the equator, 3 at elevation 54.74 degrees
    d = sphere_flake.child_directions()
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert np.allclose(d[:6, 2], 0.0) and np.allclose(np.degrees(np.arcsin(d[6:, 2])), 54.74)


def test_uv_sphere_is_closed_and_outward():
    verts, tris = sphere_flake.uv_sphere(24, 12)
    assert len(verts) == 2 + 11 * 24 and len(tris) == 2 * 24 * 11
    t = verts[tris]
    assert np.all(np.einsum("ij,ij->i", _normals(t), t.mean(axis=1)) > 0)
    edges = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    assert np.all(np.unique(edges, axis=0, return_counts=True)[1] == 2)


@pytest.mark.parametrize("name,level", [("sphere_flake_1", 1), ("sphere_flake_3", 3)])
def test_flake_scene(factory, name, level):
    bpy = factory
    scene = sample_scenes.build(name)
    flakes = [o for o in scene.objects if o.name == "Sphere Flake"]
    assert len(flakes) == 1
    flake = flakes[0]
    n = sphere_flake.sphere_count(level)
    seg, rings = flake["ilv_segments"], flake["ilv_rings"]
    assert flake["ilv_sphere_count"] == n and flake["ilv_level"] == level
    assert (seg, rings) == (24, 12)
    assert len(flake.data.vertices) == n * (2 + (rings - 1) * seg)
    tri_count = common.triangle_count(flake)
    assert tri_count == n * 2 * seg * (rings - 1)  # 5280 at level 1, 432960 at level 3
    assert all(p.use_smooth for p in flake.data.polygons[:100])
    assert flake.material_slots[0].material.name == "Glass"
    meshes = [o for o in scene.objects if o.type == "MESH"]
    assert len(meshes) == 7
    total = sum(common.triangle_count(o) for o in meshes)
    assert total == tri_count + ROOM_TRIANGLES["sphere_flake"]
    # bounds: the flake sits on the floor at z = -0.5, inside the room
    co = np.empty(len(flake.data.vertices) * 3)
    flake.data.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    assert co[:, 2].min() == pytest.approx(-0.5, abs=1e-6)
    assert np.abs(co[:, :2]).max() < 3.0
    floor = _mesh_triangles(scene.objects["Floor"])
    assert np.allclose(floor[..., 2], -0.5) and np.abs(floor[..., :2]).max() == pytest.approx(3.0)
    assert _mesh_triangles(scene.objects["Ceiling"])[..., 2] == pytest.approx(np.full((2, 3), 3.0))
    # one square area light of size 1 under the ceiling, pointing down
    lights = [o for o in scene.objects if o.type == "LIGHT"]
    assert len(lights) == 1
    light = lights[0]
    assert light.data.type == "AREA" and light.data.shape == "SQUARE" and light.data.size == 1.0
    assert light.data.energy == pytest.approx(sphere_flake.LIGHT_POWER)
    assert tuple(light.location) == pytest.approx((0.0, 0.0, 2.95))
    bpy.context.view_layer.update()
    assert -np.array(light.matrix_world)[:3, 2] == pytest.approx((0.0, 0.0, -1.0))
    # Haines' view
    cam = scene.camera
    assert tuple(cam.location) == pytest.approx((2.1, 1.3, 1.7))
    view = -np.array(cam.matrix_world)[:3, 2]
    assert view == pytest.approx(-np.array((2.1, 1.3, 1.7)) / np.linalg.norm((2.1, 1.3, 1.7)))
    assert math.degrees(cam.data.angle) == pytest.approx(45.0)
    v = _camera_view(bpy, scene, (0.0, 0.0, 0.0))
    assert v.x == pytest.approx(0.5) and v.y == pytest.approx(0.5)


def test_flake_level_1_is_closed(factory):
    scene = sample_scenes.build("sphere_flake_1")
    assert _is_closed(scene.objects["Sphere Flake"])


def test_flake_coarser_tessellation_deep():
    assert sphere_flake.tessellation_for_level(3) == (24, 12)
    s4, r4 = sphere_flake.tessellation_for_level(4)
    s5, r5 = sphere_flake.tessellation_for_level(5)
    assert s4 * r4 < 24 * 12 and s5 * r5 <= s4 * r4


def test_flake_custom_tessellation(factory):
    scene = sphere_flake.build(level=2, segments=8, rings=4)
    flake = scene.objects["Sphere Flake"]
    assert common.triangle_count(flake) == 91 * 2 * 8 * 3


# --- packaging: registry, file-path import, command line --------------------

def test_registry():
    # the paper's four, then the user scenes (tests/blender/test_user_scenes.py)
    assert tuple(SCENE_NAMES) == sample_scenes.PAPER_SCENES
    assert set(sample_scenes.SCENES) == set(SCENE_NAMES) | set(sample_scenes.USER_SCENES) | set(sample_scenes.STRESS_SCENES)
    for name in SCENE_NAMES:
        assert os.path.isfile(sample_scenes.module_file(name))
        assert callable(sample_scenes.load(name).build)
    with pytest.raises(KeyError):
        sample_scenes.load("no_such_scene")


@pytest.mark.parametrize("name", ["cornell_box_2", "sphere_flake_1"])
def test_import_by_file_path(factory, name):
    path = os.path.join(ROOT, "sample_scenes", name + ".py")
    spec = importlib.util.spec_from_file_location("ilv_test_" + name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    scene = module.build(resolution=(40, 30))
    assert scene.render.resolution_x == 40 and scene.camera is not None


def test_script_saves_blend(factory, tmp_path):
    bpy = factory
    out = tmp_path / "cb1.blend"
    script = os.path.join(ROOT, "sample_scenes", "cornell_box_1.py")
    proc = subprocess.run([sys.executable, script, str(out), "--resolution", "48", "32"],
                          cwd=str(tmp_path), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert out.is_file()
    bpy.ops.wm.open_mainfile(filepath=str(out))
    scene = bpy.context.scene
    assert (scene.render.resolution_x, scene.render.resolution_y) == (48, 32)
    assert "Tall Block" in scene.objects and scene.camera is not None
