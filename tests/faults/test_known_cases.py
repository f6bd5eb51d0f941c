"""The cases issue 19 found handled well (its first paragraph), kept that way: each asserts its outcome.

Every scene is tiny (32-48 px, ``fast_settings``) and runs in this process: none of these cases hangs
or crashes today, so a subprocess would only cost time. The geometry cases (text, curves, metaballs,
instances) light their objects with an Emission shader against a black world, so that where an
object is seen can be compared, pixel for pixel, with where Cycles sees it. The long runs of the
same cases (a 5M-triangle F12, 1,000 random views, a resize storm) are ``bench --parts faults``
(``benchmarks/bench/faults.py``, whose view and size generators the viewport tests here use).
"""
import math
import time

import numpy as np
import pytest

import sample_scenes
from benchmarks.bench.faults import random_views, resize_sizes
from blender_util import StandInEngine, fast_settings, render_with_engine
from ilv_engine.blender import final_render
from ilv_engine.blender.export import export_scene
from ilv_engine.blender.reference import render_cycles
from ilv_engine.ilv import ILVSettings
from ilv_engine.imageio import read_rgb
from ilv_engine.scene import Camera
from ilv_engine.session import ViewportSession
from ilv_engine.settings import RenderSettings

RES = 48
HANG_S = 120  # a hang detector: each render here takes well under 5 s


# --------------------------------------------------------------------------- helpers

def _stage(bpy, res=RES):
    """A camera at (0, -5, 0) looking along +Y at the origin (it sees x, z in +-1.8), a black world, fast
    F12 settings."""
    scene = bpy.context.scene
    scene.render.resolution_x = scene.render.resolution_y = res
    scene.render.resolution_percentage = 100
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    cam.location, cam.rotation_euler = (0.0, -5.0, 0.0), (math.pi / 2, 0.0, 0.0)
    scene.collection.objects.link(cam)
    scene.camera = cam
    scene.world = None
    fast_settings(scene)
    return scene


def _emission(bpy, name="Glow"):
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nodes = mat.node_tree.nodes
    for n in [n for n in nodes if n.type != "OUTPUT_MATERIAL"]:
        nodes.remove(n)
    emit = nodes.new("ShaderNodeEmission")
    emit.inputs["Strength"].default_value = 1.0
    mat.node_tree.links.new(emit.outputs[0], nodes["Material Output"].inputs["Surface"])
    return mat


def _link(bpy, obj, material=None):
    bpy.context.scene.collection.objects.link(obj)
    if material is not None:
        obj.data.materials.append(material)
    return obj


def _f12(bpy, cancel_after=None):
    """F12 through ``render_final`` with a stand-in engine: (engine, (H, W, 3) image top row first or None
    when no result was written, seconds). A result is written at most once."""
    engine = StandInEngine(cancel_after=cancel_after)
    t0 = time.perf_counter()
    final_render.render_final(engine, bpy.context.evaluated_depsgraph_get())
    seconds = time.perf_counter() - t0
    assert len(engine.results) <= 1, "the result is written once at most"
    if not engine.results:
        return engine, None, seconds
    r = bpy.context.scene.render
    rgba = engine.results[0].layers[0].passes["Combined"].rect
    image = rgba.reshape(r.resolution_y, r.resolution_x, 4)[::-1, :, :3]  # Blender's rows go bottom up
    return engine, image, seconds


def _errors(engine):
    return [m for level, m in engine.reports if "ERROR" in level]


def _assert_seen_as_cycles_sees_it(bpy, image, tmp_path, min_pixels):
    """The emissive objects are where Cycles' render of the same scene shows them: no pixel is
    clearly covered (> 0.75) in one image and clearly empty (< 0.25) in the other, the half-covered
    masks overlap (IoU; thin strokes make their edge pixels flip), and the means agree."""
    render_cycles(bpy.context.scene, tmp_path / "cycles.exr", samples=32)  # edges of thin strokes: 8 samples left them noisy
    ref = read_rgb(tmp_path / "cycles.exr")
    ours, theirs = image.mean(axis=-1), ref.mean(axis=-1)
    covered = int((theirs > 0.5).sum())
    assert covered >= min_pixels, f"the scene is too small to compare: {covered} pixels"
    contradicting = int((((ours > 0.75) & (theirs < 0.25)) | ((ours < 0.25) & (theirs > 0.75))).sum())
    assert contradicting <= max(1, covered // 100), f"{contradicting} pixels covered in one image, empty in the other"
    a, b = ours > 0.5, theirs > 0.5
    iou = (a & b).sum() / max((a | b).sum(), 1)
    assert iou > 0.75, f"covered pixels differ from Cycles': IoU {iou:.3f} ({a.sum()} vs {b.sum()})"
    assert image.mean() == pytest.approx(ref.mean(), rel=0.1)


def _assert_clean_render(engine, image, seconds):
    assert seconds < HANG_S, f"the render took {seconds:.0f} s"
    assert image is not None, "no result was written"
    assert np.isfinite(image).all()
    assert not _errors(engine), engine.reports


# --------------------------------------------------------------------------- empty and broken scenes

def test_empty_scene_renders_black_and_says_so(addon, factory, tmp_path):
    """Known case: an empty scene (a camera only). Expected: F12 (Blender's operator) ends with a
    finite black image, and the stand-in engine's reports say there is nothing to render."""
    bpy = factory
    scene = _stage(bpy, res=8)
    img = read_rgb(render_with_engine(bpy, scene, tmp_path / "empty.exr"))
    assert np.isfinite(img).all() and img.max() == 0.0
    engine, image, seconds = _f12(bpy)
    _assert_clean_render(engine, image, seconds)
    assert image.max() == 0.0
    assert any("nothing to render" in m for _, m in engine.reports), engine.reports


def test_nan_vertices_zero_area_faces_and_odd_materials_render_and_leave_the_mesh_alone(addon, factory, tmp_path):
    """Known case: NaN vertices, a zero-area face, an unsupported shader (Toon), no lights
    (moved from tests/blender/test_engine.py). Expected: F12 ends with a finite image, the
    mesh's vertices are unchanged (NaN stays NaN), and the dropped triangles are counted in a
    warning, not an error."""
    bpy = factory
    scene = _stage(bpy, res=8)
    mesh = bpy.data.meshes.new("Bad")
    mesh.from_pydata([(0, 0, -5), (1, 0, -5), (0, 1, -5), (float("nan"), 0, -5), (2, 0, -5)],
                     [], [(0, 1, 2), (0, 3, 1), (0, 1, 4)])  # a good face, a NaN face, a zero-area face
    obj = _link(bpy, bpy.data.objects.new("Bad", mesh))
    mat = bpy.data.materials.new("Toon")
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nodes = mat.node_tree.nodes
    toon = nodes.new("ShaderNodeBsdfToon")
    mat.node_tree.links.new(toon.outputs[0], nodes["Material Output"].inputs["Surface"])
    obj.data.materials.append(mat)
    verts_before = [tuple(v.co) for v in mesh.vertices]
    img = read_rgb(render_with_engine(bpy, scene, tmp_path / "bad.exr"))
    assert np.isfinite(img).all()
    after = [tuple(v.co) for v in mesh.vertices]
    assert len(after) == len(verts_before)
    assert all(a == b or (np.isnan(a).any() and np.isnan(b).any()) for a, b in zip(after, verts_before))
    engine, image, seconds = _f12(bpy)
    _assert_clean_render(engine, image, seconds)
    assert any("non-finite" in m and "zero-area" in m for level, m in engine.reports if "WARNING" in level), \
        engine.reports


# --------------------------------------------------------------------------- geometry that is not a mesh

def test_text_renders_where_cycles_shows_it(addon, factory, tmp_path):
    """Known case: a text (FONT) object, extruded. Expected: F12 ends with a finite image, no
    error, the glyphs cover the pixels Cycles shows them in; the text's body is unchanged."""
    bpy = factory
    _stage(bpy)
    curve = bpy.data.curves.new("Title", "FONT")
    curve.body, curve.extrude, curve.align_x, curve.align_y, curve.size = "ILV", 0.1, "CENTER", "CENTER", 1.4
    obj = _link(bpy, bpy.data.objects.new("Title", curve), _emission(bpy))
    obj.rotation_euler = (math.pi / 2, 0.0, 0.0)  # the glyphs face the camera (-Y)
    engine, image, seconds = _f12(bpy)
    _assert_clean_render(engine, image, seconds)
    assert curve.body == "ILV"
    _assert_seen_as_cycles_sees_it(bpy, image, tmp_path, min_pixels=80)


def test_curves_with_and_without_a_bevel(addon, factory, tmp_path):
    """Known case: Curve objects: a bevelled Bezier circle (a tube) and a curve without bevel or
    extrusion (no surface: Cycles shows nothing of it either). Expected: F12 ends with a finite
    image, no error, the tube where Cycles shows it; the curves' points are unchanged."""
    bpy = factory
    _stage(bpy)
    glow = _emission(bpy)
    ring = bpy.data.curves.new("Ring", "CURVE")
    spline = ring.splines.new("BEZIER")
    spline.bezier_points.add(3)
    for p, (x, z) in zip(spline.bezier_points, ((1.2, 0), (0, 1.2), (-1.2, 0), (0, -1.2))):
        p.co, p.handle_left_type, p.handle_right_type = (x, 0.0, z), "AUTO", "AUTO"
    spline.use_cyclic_u = True
    ring.dimensions, ring.bevel_depth = "3D", 0.2
    _link(bpy, bpy.data.objects.new("Ring", ring), glow)
    wire = bpy.data.curves.new("Wire", "CURVE")
    wire.dimensions = "3D"
    line = wire.splines.new("POLY")
    line.points.add(1)
    line.points[0].co, line.points[1].co = (-2, -1, -2, 1), (2, -1, 2, 1)
    _link(bpy, bpy.data.objects.new("Wire", wire), glow)
    points_before = [tuple(p.co) for p in spline.bezier_points]
    engine, image, seconds = _f12(bpy)
    _assert_clean_render(engine, image, seconds)
    assert [tuple(p.co) for p in spline.bezier_points] == points_before
    _assert_seen_as_cycles_sees_it(bpy, image, tmp_path, min_pixels=100)


def test_metaballs_render_where_cycles_shows_them(addon, factory, tmp_path):
    """Known case: a metaball object of three balls (merged into one surface). Expected: F12
    ends with a finite image, no error, the surface where Cycles shows it."""
    bpy = factory
    _stage(bpy)
    mball = bpy.data.metaballs.new("Blob")
    mball.resolution = mball.render_resolution = 0.2
    for x in (-0.8, 0.0, 0.8):
        el = mball.elements.new()
        el.co, el.radius = (x, 0.0, 0.4 * x), 0.7
    _link(bpy, bpy.data.objects.new("Blob", mball), _emission(bpy))
    engine, image, seconds = _f12(bpy)
    _assert_clean_render(engine, image, seconds)
    assert len(mball.elements) == 3
    _assert_seen_as_cycles_sees_it(bpy, image, tmp_path, min_pixels=200)


def test_collection_and_geometry_node_instances(addon, factory, tmp_path):
    """Known case: instances: a collection (reachable only through them) instanced by three
    empties, and cubes instanced on points by geometry nodes. Expected: F12 ends with a finite
    image, no error, every instance where Cycles shows it."""
    bpy = factory
    _stage(bpy)
    glow = _emission(bpy)
    bpy.ops.mesh.primitive_ico_sphere_add(radius=0.4, subdivisions=2, location=(0, 0, 0.8))
    src = bpy.context.object
    src.data.materials.append(glow)
    coll = bpy.data.collections.new("Source")
    bpy.context.scene.collection.objects.unlink(src)
    coll.objects.link(src)
    for x in (-1.1, 0.0, 1.1):
        empty = bpy.data.objects.new(f"Inst{x}", None)
        empty.instance_type, empty.instance_collection, empty.location = "COLLECTION", coll, (x, 0.0, 0.0)
        bpy.context.scene.collection.objects.link(empty)
    bpy.ops.mesh.primitive_plane_add()
    holder = bpy.context.object
    holder.data.materials.append(glow)
    tree = bpy.data.node_groups.new("Scatter", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    tree.nodes.new("NodeGroupInput")
    out = tree.nodes.new("NodeGroupOutput")
    line = tree.nodes.new("GeometryNodeMeshLine")
    line.inputs["Count"].default_value = 4
    line.inputs["Offset"].default_value = (0.8, 0.0, 0.0)
    cube = tree.nodes.new("GeometryNodeMeshCube")
    cube.inputs["Size"].default_value = (0.5, 0.5, 0.5)
    iop = tree.nodes.new("GeometryNodeInstanceOnPoints")
    material = tree.nodes.new("GeometryNodeSetMaterial")
    material.inputs["Material"].default_value = glow
    tree.links.new(line.outputs[0], iop.inputs["Points"])
    tree.links.new(cube.outputs[0], iop.inputs["Instance"])
    tree.links.new(iop.outputs[0], material.inputs["Geometry"])
    tree.links.new(material.outputs[0], out.inputs[0])
    holder.modifiers.new("GN", "NODES").node_group = tree
    holder.location = (-1.2, 0.0, -0.9)
    model = export_scene(bpy.context.evaluated_depsgraph_get())
    assert model.triangle_count == 3 * len(src.data.polygons) + 4 * 12
    engine, image, seconds = _f12(bpy)
    _assert_clean_render(engine, image, seconds)
    _assert_seen_as_cycles_sees_it(bpy, image, tmp_path, min_pixels=150)


# --------------------------------------------------------------------------- cancel

@pytest.mark.parametrize("method", ["RT", "ILV"])
@pytest.mark.parametrize("cancel_after", [0.0, 0.3])
def test_f12_cancel_returns_promptly(addon, factory, method, cancel_after):
    """Known case: Esc during F12 (Blender's ``test_break``), at once and while rendering, with
    either method. Expected: render_final returns soon after the cancel is first seen (the issue
    measured 0.07-0.63 s; the bound leaves a loaded machine slack, and the whole render would
    take several times longer), writes its result at most once (finite if it does), and reports
    the cancel."""
    bpy = factory
    # per-tile work as small as the engine test that bounds the cancel at 1.5 s (4 samples), many tiles
    scene = fast_settings(sample_scenes.build("cornell_box_1", resolution=(192, 192)), m=16, n=32, samples=4)
    scene.ilv_preview.method = method
    engine, image, seconds = _f12(bpy, cancel_after=cancel_after)
    returned = engine.t0 + seconds
    assert engine.cancel_seen_at is not None, "the render ended before the cancel: make it longer"
    assert returned - engine.cancel_seen_at < 5.0, f"returned {returned - engine.cancel_seen_at:.2f} s after the cancel"
    assert image is None or np.isfinite(image).all()
    assert any("cancel" in m for _, m in engine.reports), engine.reports


# --------------------------------------------------------------------------- the viewport session

@pytest.fixture(scope="module")
def cornell_model():
    """Cornell Box 1 as the viewport exports it (no camera: the views bring their own)."""
    import bpy

    sample_scenes.build("cornell_box_1", resolution=(32, 32))
    model = export_scene(bpy.context.evaluated_depsgraph_get(), camera=False)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return model


VIEW_SETTINGS = RenderSettings(light_samples=2, gather_m=8, gather_n=16, threads=1)
VIEW_ILV = ILVSettings(gather_m=8, gather_n=16)


def _viewport_session(model, method):
    """A session as the viewport makes one (progressive first pictures, a few records a frame)."""
    from ilv_engine.blender.viewport import VIEWPORT_RECORDS_PER_FRAME

    return ViewportSession(model, VIEW_SETTINGS, method, VIEW_ILV, fraction=0.08, seed=0, progressive=True,
                           records_per_frame=VIEWPORT_RECORDS_PER_FRAME)


@pytest.mark.parametrize("method", ["ilv", "rc"])
def test_random_views_give_finite_frames(cornell_model, method):
    """Known case: random viewport views (eyes inside, outside and in the walls of the room, any
    direction and roll, 5-170 degree and orthographic lenses, 1-24 px sizes), one after the
    other in one session. Expected: every step returns a finite image of the view's size, no
    exception, in a bounded time; the session ends cleanly."""
    session = _viewport_session(cornell_model, method)
    t0 = time.perf_counter()
    try:
        for cam in random_views(cornell_model.bounds(), 200, seed=19, max_size=24):
            r = session.step(cam)
            assert r.image.shape == (cam.height, cam.width, 3)
            assert np.isfinite(r.image).all(), (cam.view_matrix, cam.projection_matrix)
    finally:
        session.close()
    assert time.perf_counter() - t0 < HANG_S


def test_resized_viewports_keep_working(cornell_model):
    """Known case: a viewport resized to extremes (1 x 1, 3 x 1000, 1000 x 3, a 2560 x 1440 one
    once at a tiny budget: a 3840 x 2160 first picture takes 7-12 s here, its hole filling most
    of it, so UHD is left to ``bench --parts faults``) between ordinary sizes, the camera still.
    Expected: every frame has the viewport's size and finite pixels, no exception, and the
    session ends cleanly."""
    session = ViewportSession(cornell_model, VIEW_SETTINGS, "ilv", VIEW_ILV, fraction=0.002, seed=0,
                              progressive=True, records_per_frame=2)
    eye, target = (-2.78, -8.0, 2.73), (-2.78, 2.8, 2.73)
    t0 = time.perf_counter()
    try:
        sizes = [(64, 48), (1, 1), (3, 1000), (1000, 3), (64, 48), (2560, 1440), (1, 1)]
        sizes += resize_sizes(12, seed=19, max_size=200)
        for w, h in sizes:
            r = session.step(Camera.look_at(eye, target, fov_deg=40, width=w, height=h))
            assert r.image.shape == (h, w, 3) and np.isfinite(r.image).all(), (w, h)
        assert r.image.mean() > 0  # the room is still there after the storm
    finally:
        session.close()
    assert time.perf_counter() - t0 < HANG_S
