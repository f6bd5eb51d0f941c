"""Finding 2, in Blender: a scene far from the world origin (geo-referenced terrain, an architect's
site coordinates) renders as it does at the origin.

float32 resolves 6 cm at x = 1e6 and 1 m at 1e7: world coordinates there leave a 1 m cube a few
float32 steps wide. The export measures such a scene from a point near its centre
(``SceneModel.origin``, ``scene.recentred_origin``), in float64 before the cast, and cameras and
lights follow, so the model is the origin's scene moved by a whole number of metres: its image is
the origin's image up to rounding. Scenes near the origin are modelled exactly as before (origin 0).
"""
import time

import numpy as np
import pytest

from ilv_engine.blender.export import export_scene
from ilv_engine.integrator import RenderContext
from ilv_engine.methods import render
from ilv_engine.metrics import relmse
from ilv_engine.settings import RenderSettings


def _room(bpy, dx=0.0):
    """A 4 x 4 x 3 m room with a block, a point light and a camera inside, at whole-metre locations
    moved by ``dx`` in x (whole metres too: Blender's float32 locations hold them exactly, at 1e7 as
    at the origin, so both scenes are the same scene)."""
    scene = bpy.context.scene
    scene.render.resolution_x = scene.render.resolution_y = 40
    scene.render.resolution_percentage = 100

    def box(name, lo, hi, location, colour):
        (x0, y0, z0), (x1, y1, z1) = lo, hi
        verts = [(x, y, z) for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)]
        faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
        mesh = bpy.data.meshes.new(name)
        mesh.from_pydata(verts, [], faces)
        mat = bpy.data.materials.new(name)
        mat.diffuse_color = (*colour, 1.0)
        if bpy.app.version < (5, 0, 0):
            mat.use_nodes = True
        mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (*colour, 1.0)
        mesh.materials.append(mat)
        obj = bpy.data.objects.new(name, mesh)
        obj.location = (location[0] + dx, location[1], location[2])
        scene.collection.objects.link(obj)

    box("Room", (-2, -2, 0), (2, 2, 3), (0, 0, 0), (0.7, 0.7, 0.7))
    box("Block", (-0.6, -0.2, 0), (0.4, 0.8, 1.2), (0, 1, 0), (0.7, 0.1, 0.1))
    light = bpy.data.objects.new("Light", bpy.data.lights.new("Light", "POINT"))
    light.data.energy, light.data.shadow_soft_size = 400.0, 0.1
    light.location = (1 + dx, 0, 2)
    scene.collection.objects.link(light)
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    cam.location = (dx, -1, 1)
    cam.rotation_euler = (1.45, 0.0, 0.3)
    cam.data.lens = 18
    scene.collection.objects.link(cam)
    scene.camera = cam


def _render(bpy, method="rt"):
    model = export_scene(bpy.context.evaluated_depsgraph_get())
    st = RenderSettings().with_(threads=1, pixel_samples=2, gather_m=4, gather_n=8, light_samples=1, seed=3)
    result, _ = render(RenderContext.build(model), model.camera, st, method)
    return model, result.combined


def test_a_scene_near_the_origin_is_modelled_as_before(addon, factory):
    """Expected: origin 0 for a scene at the origin, and for it moved by 4 km (float32 still
    resolves 0.5 mm there)."""
    bpy = factory
    _room(bpy)
    assert not export_scene(bpy.context.evaluated_depsgraph_get()).origin.any()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    _room(bpy, 4000.0)
    moved = export_scene(bpy.context.evaluated_depsgraph_get())
    assert not moved.origin.any() and moved.triangles[..., 0].min() > 3990


@pytest.mark.parametrize("dx", [1e6, 1e7])
@pytest.mark.parametrize("method", ["rt", "ilv"])
def test_a_scene_far_from_the_origin_renders_as_at_the_origin(addon, factory, dx, method):
    """Expected: the room moved by 1e6 or 1e7 m gives the origin's image with the same seed
    (relMSE < 1e-3; modelled in world coordinates its walls sat a float32 step of 0.06-1 m off and
    rays left the room)."""
    bpy = factory
    _room(bpy)
    near_model, near = _render(bpy, method)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    _room(bpy, dx)
    far_model, far = _render(bpy, method)
    assert abs(far_model.origin[0] - dx) < 10.0
    assert far_model.triangle_count == near_model.triangle_count == 24
    moved = far_model.origin[0] - dx   # the far model is the near one moved by this (whole metres)
    assert np.abs(far_model.triangles - (near_model.triangles - [moved, 0, 0])).max() < 1e-5
    assert np.isfinite(far).all() and near.mean() > 0.01
    assert relmse(far, near) < 1e-3, relmse(far, near)
    assert np.allclose(far_model.camera.position, near_model.camera.position - [moved, 0, 0], atol=1e-4)


def test_the_viewport_of_a_far_scene_measures_its_view_from_the_models_origin(addon, factory):
    """Expected: the viewport (its controller, given Blender's float32 view matrix in world space,
    1e6 m out) hands the worker the view measured from the exported model's origin, so the frame
    shows the lit room (a view 1e6 m off the model would see nothing: a black frame)."""
    import types

    from blender_util import StandInTexture, StandInViewportEngine
    from ilv_engine.blender import viewport

    bpy = factory
    _room(bpy, 1e6)
    p = bpy.context.scene.ilv_preview
    p.gather_m, p.gather_n, p.record_gather_m, p.record_gather_n = 4, 8, 4, 8
    depsgraph = bpy.context.evaluated_depsgraph_get()
    cam = bpy.context.scene.camera
    rv3d = types.SimpleNamespace(view_matrix=np.array(cam.matrix_world.inverted(), np.float32),
                                 window_matrix=np.array(cam.calc_matrix_camera(depsgraph, x=24, y=24)),
                                 is_perspective=True)
    context = types.SimpleNamespace(region=types.SimpleNamespace(width=24, height=24), region_data=rv3d)
    controller = viewport.ViewportController()
    controller.texture = StandInTexture()
    engine = StandInViewportEngine()
    try:
        controller.view_update(engine, bpy.context, depsgraph)
        assert controller.origin[0] == 1e6
        controller.view_draw(engine, context, depsgraph)
        posted = controller._posted[0]
        assert np.allclose(posted.position, np.array(cam.location) - controller.origin, atol=0.2)  # float32 view
        worker = controller.worker
        t0 = time.perf_counter()
        while worker.latest()[1] < 3 and time.perf_counter() - t0 < 60:
            controller.view_draw(engine, context, depsgraph)
            time.sleep(0.05)
        image = worker.latest()[0]
        assert worker.error is None, worker.error
        assert image is not None and np.isfinite(image).all() and image.mean() > 0.02, None if image is None else image.mean()
    finally:
        controller.free()
        viewport.stop_redraw_timer()
