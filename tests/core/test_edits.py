"""Scene edits (``edits``, ``ViewportSession.update_scene``): what changed, and which cached light survives."""
import threading

import numpy as np
import pytest

from core_util import box, smooth_sphere
from ilv_engine.edits import affected_points, affected_records, diff_scenes, hidden_from
from ilv_engine.ilv import ILVSettings
from ilv_engine.integrator import RenderContext
from ilv_engine.scene import POINT, Camera, SceneModel
from ilv_engine.session import ViewportSession
from ilv_engine.settings import RenderSettings

SETTINGS = RenderSettings(light_samples=2, gather_m=8, gather_n=16, threads=1)
ILV = ILVSettings(gather_m=8, gather_n=16)


def room(block_at=(-0.4, -0.2), block_color=(0.8, 0.2, 0.2), light=(0.3, -0.2, 1.7)):
    """A closed 2 x 2 x 2 room with a small block on the floor and a point light under the ceiling."""
    sc = SceneModel()
    w = sc.materials.add("wall", base_color=(0.7, 0.7, 0.7), specular=0.0)
    r = sc.materials.add("red", base_color=block_color, specular=0.0)
    sc.add_mesh(box((-1, -1, 0), (1, 1, 2)), w, name="Room")
    x, y = block_at
    sc.add_mesh(box((x, y, 0), (x + 0.3, y + 0.3, 0.3)), r, name="Block")
    sc.lights.add(POINT, position=light, power=(60.0,) * 3, radius=0.05)
    return sc


def test_diff_scenes_names_what_changed():
    a = room()
    assert diff_scenes(a, room()).empty
    moved = diff_scenes(a, room(block_at=(0.3, 0.3)))
    assert not moved.full and moved.objects == ["Block"] and len(moved.boxes) == 2 and len(moved.new_boxes) == 1
    np.testing.assert_allclose(moved.new_boxes[0], [[0.3, 0.3, 0.0], [0.6, 0.6, 0.3]], atol=1e-6)
    recoloured = diff_scenes(a, room(block_color=(0.1, 0.1, 0.9)))
    assert not recoloured.full and recoloured.objects == ["Block"]
    assert diff_scenes(a, room(light=(0.0, 0.0, 1.5))).full  # a light moved: the light is different everywhere
    world = room()
    world.world = np.array([0.1, 0.1, 0.1], np.float32)
    assert diff_scenes(a, world).full
    glowing = room()
    glowing.materials.emission[1] = (5.0, 0.0, 0.0)
    assert diff_scenes(a, glowing).full  # an emitter changed: its light reaches everything it sees
    assert diff_scenes(None, a).full


def test_affected_points_are_near_the_object_in_its_shadow_or_see_much_of_it():
    a, b = room(), room(block_at=(0.3, 0.3))
    edit = diff_scenes(a, b)
    pts = np.array([
        [-0.25, -0.05, 0.0],   # on the floor under the block's old place
        [0.45, 0.45, 0.3],     # on top of the block's new place
        [0.9, 0.9, 0.0],       # floor beyond the new place, its line to the light crosses the block
        [0.0, 0.99, 1.9],      # far wall up near the ceiling, the block small and far
        [-0.99, 0.9, 1.8],     # another far corner
    ])
    nrm = np.array([[0, 0, 1], [0, 0, 1], [0, 0, 1], [0, -1, 0], [1, 0, 0]], np.float64)
    hit = affected_points(edit, pts, nrm, b.lights, diagonal=np.sqrt(12.0))
    assert hit.tolist() == [True, True, True, False, False]
    # the shadow test alone (no solid-angle test): a floor point in the block's new shadow, beyond
    # the near margin, and one beside it in the light
    up = np.array([[0, 0, 1.0], [0, 0, 1.0]])
    shadow = affected_points(edit, np.array([[0.64, 0.72, 0.0], [0.9, 0.2, 0.0]]), up, b.lights, np.sqrt(12.0),
                             solid_angle=10.0)
    assert shadow.tolist() == [True, False]
    # records: the same region and solid-angle tests (no shadow test: records hold indirect light)
    rec = affected_records(edit, pts, nrm, np.sqrt(12.0))
    assert rec[:2].all() and not rec[3:].any()
    # the camera's line of sight through the new place hides what lies behind it
    eye = np.array([0.45, -0.9, 0.15])
    assert hidden_from(eye, np.array([[0.45, 0.99, 0.15], [-0.8, 0.99, 1.5]]), edit.new_boxes).tolist() == [True,
                                                                                                        False]


def cam(w=24, h=20):
    return Camera.look_at((0.0, -0.95, 1.0), (0.0, 1.0, 0.7), fov_deg=70, width=w, height=h)


def hall(block_x=-1.8):
    """A 4 x 4 x 2.5 room, a 0.3 m block by the far left corner, a light above the middle."""
    sc = SceneModel()
    w = sc.materials.add("wall", base_color=(0.7, 0.7, 0.7), specular=0.0)
    r = sc.materials.add("red", base_color=(0.8, 0.2, 0.2), specular=0.0)
    sc.add_mesh(box((-2, -2, 0), (2, 2, 2.5)), w, name="Room")
    sc.add_mesh(box((block_x, 1.2, 0), (block_x + 0.3, 1.5, 0.3)), r, name="Block")
    sc.lights.add(POINT, position=(0.0, 0.0, 2.2), power=(200.0,) * 3, radius=0.05)
    return sc


HALL_CAM = Camera.look_at((0.0, -1.9, 1.3), (0.0, 2.0, 0.9), fov_deg=75, width=32, height=24)


@pytest.mark.parametrize("method", ["rc", "ilv"])
def test_moving_an_object_keeps_what_it_cannot_reach_and_converges_to_the_edited_scene(method):
    c = cam(32, 24)
    s = ViewportSession(room(), SETTINGS, method, ILV, fraction=0.25, seed=1)
    for _ in range(12):
        s.step(c)
    alive_before = int(s.points.alive.sum())
    records_before = len(s.cache) if s.cache is not None else 0
    edited = room(block_at=(0.3, 0.3))
    edit = s.update_scene(edited)
    assert not edit.full and edit.objects == ["Block"]
    # a small room: the block is near most of what the camera sees, and most cached light goes
    assert 0 < edit.points_dropped < alive_before
    if method == "ilv":
        assert 0 < edit.records_dropped <= records_before
        assert s.cache.forgotten == edit.records_dropped
        # forgotten records no longer serve lookups
        q, r = s.cache.spatial.contains(s.cache.records.position)
        assert not np.isin(r, np.flatnonzero(s.cache.records.radius == 0)).any()
    assert s.ctx.scene is edited  # the tracer sees the new geometry
    for _ in range(60):
        img = s.step(c).image
    fresh = ViewportSession(edited, SETTINGS, method, ILV, fraction=0.25, seed=1)
    for _ in range(60):
        ref = fresh.step(c).image
    assert img.mean() == pytest.approx(ref.mean(), rel=0.05)
    # measured 0.0125 (rc) and 0.0385 (ilv)
    assert np.abs(img - ref).mean() / ref.mean() < {"rc": 0.025, "ilv": 0.08}[method]
    # the block's new place shows red: its own points, not the floor's
    from ilv_engine.camera import project

    px, py, _ = project(c, np.array([[0.45, 0.3, 0.15]]))  # the block's front face
    pixel = img[int(py[0]), int(px[0])]
    assert pixel[0] > 1.5 * pixel[2]


def test_a_light_edit_rebuilds_every_cache():
    s = ViewportSession(room(), SETTINGS, "ilv", ILV, fraction=0.25, seed=1)
    for _ in range(3):
        s.step(cam())
    edit = s.update_scene(room(light=(0.0, 0.0, 1.5)))
    assert edit.full and len(s.points) == 0 and len(s.cache) == 0


def test_an_edit_behind_the_camera_leaves_the_view_alone():
    # the block moves within the part of the room behind the camera: the view's points all stay
    c = Camera.look_at((0.0, 0.0, 1.0), (0.0, 1.0, 1.0), fov_deg=40, width=24, height=20)
    s = ViewportSession(room(block_at=(-0.4, -0.9)), SETTINGS, "rc", fraction=0.25, seed=1)
    for _ in range(4):
        s.step(c)
    alive = int(s.points.alive.sum())
    edit = s.update_scene(room(block_at=(0.2, -0.9)))
    assert not edit.full
    # only points in the block's shadow or close to it go; most of the view's stay
    assert edit.points_kept > 0.5 * alive


@pytest.mark.parametrize("method", ["rc", "ilv"])
def test_an_edit_far_from_most_of_the_view_keeps_most_of_its_cached_light(method):
    s = ViewportSession(hall(), SETTINGS, method, ILV, fraction=0.25, seed=1)
    for _ in range(8):
        s.step(HALL_CAM)
    alive = int(s.points.alive.sum())
    records = len(s.cache) if s.cache is not None else 0
    edit = s.update_scene(hall(block_x=-1.2))
    assert not edit.full and edit.points_dropped > 0
    assert edit.points_kept > 0.6 * alive
    if method == "ilv":
        assert edit.records_dropped < 0.5 * records
    for _ in range(40):
        img = s.step(HALL_CAM).image
    fresh = ViewportSession(hall(block_x=-1.2), SETTINGS, method, ILV, fraction=0.25, seed=1)
    for _ in range(48):
        ref = fresh.step(HALL_CAM).image
    assert img.mean() == pytest.approx(ref.mean(), rel=0.05)
    # measured 0.020 (rc) and 0.047 (ilv)
    assert np.abs(img - ref).mean() / ref.mean() < {"rc": 0.04, "ilv": 0.095}[method]


def _textured_room(pixel=(0.9, 0.1, 0.1, 1.0), base_color_link=True):
    """``room()`` whose block's material reads an image (a 1 x 1 texture of ``pixel``) through a graph."""
    from ilv_engine.textures import closures  # noqa: F401  (registers the BSDF nodes)
    from ilv_engine.textures.graph import Link, Node, ShaderGraph
    from ilv_engine.textures.images import ImageTexture

    sc = room()
    red = sc.materials.names.index("red")
    sc.images = [ImageTexture.from_pixels("paint", np.asarray(pixel, np.float32), 1, 1, is_float=True, srgb=False)]
    color = Link(0, "Color") if base_color_link else (0.5, 0.5, 0.5, 1.0)
    nodes = [Node("TEX_IMAGE", {}, {"image": 0, "uv": "uv:UVMap", "interpolation": "Linear", "extension": "REPEAT"}),
             Node("BSDF_PRINCIPLED", {"Base Color": color, "Specular IOR Level": 0.0})]
    sc.material_graphs = {red: ShaderGraph("red", nodes, Link(1, "BSDF"))}
    return sc


def test_an_image_or_node_edit_reaches_only_the_objects_using_that_material():
    a = _textured_room()
    assert diff_scenes(a, _textured_room()).empty
    repainted = diff_scenes(a, _textured_room(pixel=(0.1, 0.9, 0.1, 1.0)))  # the image's pixels changed
    assert not repainted.full and repainted.objects == ["Block"]
    relinked = diff_scenes(a, _textured_room(base_color_link=False))  # a node input changed
    assert not relinked.full and relinked.objects == ["Block"]
    # a new environment map changes the light everywhere
    from ilv_engine.environment import Environment
    from ilv_engine.textures.images import ImageTexture

    hdri = _textured_room()
    sky = ImageTexture.from_pixels("sky", np.ones(8 * 4 * 4, np.float32), 8, 4, is_float=True, srgb=False)
    hdri.environment = Environment.equirect(sky, 1.0)
    assert diff_scenes(a, hdri).full


def glass_room(block_at=(0.25, -0.15)):
    """``room`` with a smooth glass ball above the floor under the light: its caustic lands where the block
    can be moved to."""
    sc = room(block_at=block_at, light=(0.0, 0.0, 1.8))
    glass = sc.materials.add("glass", base_color=(1, 1, 1), transmission=1.0, ior=1.5, roughness=0.0)
    tris, nrm = smooth_sphere((0.0, 0.0, 0.9), 0.3, rings=12, segments=24)
    sc.add_mesh(tris, glass, normals=nrm, name="Ball")
    return sc


CAUSTIC = SETTINGS.with_(caustic_photons=1 << 13, threads=2)


def test_an_object_edit_keeps_the_caustics_until_the_photon_thread_has_shot_its_own():
    """Dragging an object re-exports the scene on every update; each new scene's photons took a frame seconds
    (Sphere Flake 1 at 256 x 256: 4.4 s). Now the caustic cache of the scene before serves the frames while
    the photon thread shoots the edited scene's, which then replace it: the same photons a fresh context
    shoots (the block moved under the ball catches the caustic); a rebuild for an older edit that has not
    started is dropped."""
    c = cam(24, 20)
    s = ViewportSession(glass_room(), CAUSTIC, "rc", fraction=0.5, seed=1)
    try:
        s.step(c)
        before = s.ctx.caustics
        assert before is not None and before.passes == 1 and not s.ctx.caustics_carried
        gate = threading.Event()
        s._photon_pool.submit(gate.wait)  # the photon thread held: the frames below cannot have its photons
        first = s.update_scene(glass_room(block_at=(-0.6, 0.4)))
        older = s._caustics_job
        edited = glass_room(block_at=(-0.15, -0.15))  # under the ball
        edit = s.update_scene(edited)
        assert not first.full and not edit.full and edit.objects == ["Block"]
        assert older.cancelled()  # (never started: the newer edit's rebuild replaces it)
        assert s.ctx.caustics is before and s.ctx.caustics_carried
        image = s.step(c).image  # shaded with the carried cache: no photons shot in the frame
        assert np.isfinite(image).all() and s.ctx.caustics is before
        gate.set()
        assert s._caustics_job.result(timeout=120) is True
        after = s.ctx.caustics
        assert after is not before and not s.ctx.caustics_carried and after.ctx is s.ctx and after.passes == 1
        own = RenderContext.build(edited).caustics_for(s.sample_settings)
        np.testing.assert_array_equal(after.photons.position, own.photons.position)
        assert len(after.photons) != len(before.photons) or not np.array_equal(after.photons.position,
                                                                                before.photons.position)
        assert np.isfinite(s.step(c).image).all()
    finally:
        s.close()


def test_with_one_thread_an_object_edit_shoots_its_photons_in_the_next_frame():
    c = cam(24, 20)
    s = ViewportSession(glass_room(), CAUSTIC.with_(threads=1), "rc", fraction=0.5, seed=1)
    try:
        s.step(c)
        before = s.ctx.caustics
        s.update_scene(glass_room(block_at=(-0.15, -0.15)))
        assert s.ctx.caustics is None and s._caustics_job is None
        s.step(c)
        assert s.ctx.caustics is not None and s.ctx.caustics is not before and not s.ctx.caustics_carried
    finally:
        s.close()


def test_a_settings_change_while_the_photons_are_shot_keeps_its_own_cache():
    """``rebuild_caustics`` leaves a cache that ``caustics_for`` built for new settings meanwhile in place."""
    a = RenderContext.build(glass_room())
    a.caustics_for(CAUSTIC)
    b = RenderContext.build(glass_room(block_at=(-0.15, -0.15)))
    assert b.carry_caustics(a) and b.caustics is a.caustics
    mine = b.caustics_for(CAUSTIC.with_(caustic_photons=1 << 12))  # another key: built now, not carried
    assert mine is not a.caustics and not b.caustics_carried
    assert b.rebuild_caustics() is False and b.caustics is mine
    assert not RenderContext.build(glass_room()).carry_caustics(RenderContext.build(room()))  # none to carry
