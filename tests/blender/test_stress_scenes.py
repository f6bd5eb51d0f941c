"""The stress scenes (issue 16, ``sample_scenes/stress``): each builds, exports with a camera, has
the facts that make its failure happen (a 2 cm wall with the light on one side, a 1.5 cm gap, 90
degree creases, a sun through a window ...), its camera path sees the scene in the first and the
last frame, and the core's F12 (rt and ilv, tiny settings) of it is finite and not black."""
import math

import numpy as np
import pytest

import sample_scenes
from ilv_engine import methods
from ilv_engine.blender.export import export_scene
from ilv_engine.camera import camera_path, generate_rays
from ilv_engine.ilv import ILVSettings
from ilv_engine.integrator import RenderContext
from ilv_engine.scene import AREA, SPOT, SUN
from ilv_engine.settings import RenderSettings
from sample_scenes.stress import CASES, case_of, crevice, curvature, disocclusion, glossy_floor, motion_of, thin_wall

RESOLUTION = (32, 32)
TINY = RenderSettings(pixel_samples=1, gather_m=4, gather_n=8, light_samples=1)
TINY_ILV = ILVSettings(gather_m=4, gather_n=8)


def _built(bpy, name):
    """(bpy scene, SceneModel, RenderContext, cameras of the case's motion) at 32 x 32."""
    scene = sample_scenes.build(name, resolution=RESOLUTION)
    model = export_scene(bpy.context.evaluated_depsgraph_get())
    return scene, model, RenderContext.build(model), camera_path(model.camera, model, motion_of(name))


def _first_hits(ctx, cam):
    """Closest hits of the primary rays through every pixel centre, and the rays."""
    py, px = np.mgrid[0:cam.height, 0:cam.width] + 0.5
    o, d = generate_rays(cam, px.ravel(), py.ravel())
    return ctx.tracer.intersect(o, d), o, d


def _eye(model, cam):
    """A camera's eye in Blender's coordinates."""
    return np.linalg.inv(cam.view_matrix)[:3, 3] + model.origin


def _verts(obj):
    co = np.empty(3 * len(obj.data.vertices))
    obj.data.vertices.foreach_get("co", co)
    return co.reshape(-1, 3) @ np.array(obj.matrix_world)[:3, :3].T + np.array(obj.matrix_world)[:3, 3]


def _visible(ctx, model, points, target):
    """True where the segment from each world point (on or just off a surface) to ``target`` is free
    (it starts 1 mm toward the target, off the point's own surface)."""
    p = np.asarray(points, np.float64) - model.origin
    d = np.asarray(target, np.float64) - model.origin - p
    length = np.linalg.norm(d, axis=1)
    d /= length[:, None]
    start = (p + 1e-3 * d).astype(np.float32)
    return ~ctx.tracer.occluded(start, d.astype(np.float32), (0.999 * length - 1e-3).astype(np.float32))


def _bpy_lights(scene):
    return [o for o in scene.objects if o.type == "LIGHT"]


# --- the facts each case's failure needs -------------------------------------------------------

def _thin_wall(bpy, scene, model, ctx, cams):
    wall = _verts(scene.objects["Partition Wall"])
    assert np.ptp(wall[:, 0]) == pytest.approx(0.02, abs=1e-4)  # 2 cm thick
    (lamp,) = _bpy_lights(scene)
    assert lamp.location.x > 0.1  # the light is in the lit room (x > 0) ...
    for cam in (cams[0], cams[-1]):
        assert _eye(model, cam)[0] < -0.1  # ... and the camera in the unlit one all along the orbit
    # the unlit room gets direct light only through the doorway: every floor point there that sees
    # the lamp sees it along a line that crosses x = 0 inside the doorway
    gx, gy = np.meshgrid(np.linspace(-2.9, -0.05, 40), np.linspace(-1.95, 1.95, 40))
    floor = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, 1e-3)], axis=1)
    seen = _visible(ctx, model, floor, lamp.location)
    assert seen.any() and not seen.all()
    lp = np.array(lamp.location)
    t = -floor[seen, 0] / (lp[0] - floor[seen, 0])
    cross = floor[seen] + t[:, None] * (lp - floor[seen])
    assert np.all((cross[:, 1] > thin_wall.DOOR_Y[0]) & (cross[:, 1] < thin_wall.DOOR_Y[1]))
    assert np.all(cross[:, 2] < thin_wall.DOOR_HEIGHT)


def _crevice(bpy, scene, model, ctx, cams):
    block = _verts(scene.objects["Block"])
    assert crevice.ROOM_HI[1] - block[:, 1].max() == pytest.approx(0.015, abs=1e-4)  # 1.5 cm from the wall
    plate = _verts(scene.objects["Plate"])
    gap = crevice.ROOM_HI[0] - plate[:, 0]  # distance to the right wall: a wedge, closed at the back
    assert gap.min() < 0.02 and gap.max() > 0.4
    (spot,) = _bpy_lights(scene)
    assert spot.data.type == "SPOT"
    # lit at a slant: a point on the right wall deep in the crevice sees the spot, inside its cone,
    # at more than 45 degrees from the wall's normal
    inside = np.array([crevice.ROOM_HI[0] - 0.05, 1.0, 0.5])
    assert _visible(ctx, model, inside[None], spot.location)[0]
    to_light = np.array(spot.location) - inside
    axis = -np.array(spot.matrix_world)[:3, 2]
    assert np.dot(-to_light, axis) / np.linalg.norm(to_light) > math.cos(spot.data.spot_size / 2)
    assert -to_light[0] / np.linalg.norm(to_light) < math.cos(math.radians(45.0))


def _curvature(bpy, scene, model, ctx, cams):
    centres, radii = curvature.sphere_layout()
    assert len(radii) >= 100 and radii.min() >= 0.03 and radii.max() <= 0.08
    assert np.allclose(centres[:, 2], radii)  # resting on the floor
    dist = np.linalg.norm(centres[:, None] - centres[None], axis=-1) - radii[:, None] - radii[None]
    assert dist[~np.eye(len(radii), dtype=bool)].min() > 0  # none overlap
    spheres = [o for o in scene.objects if o.name.startswith("Spheres")]
    assert sum(len(o.data.vertices) for o in spheres) == len(radii) * len(curvature.sphere(0.05).verts)
    assert all(all(p.use_smooth for p in o.data.polygons) for o in spheres)
    screen = scene.objects["Folding Screen"].data
    normals = np.array([p.normal for p in screen.polygons])
    assert len(normals) >= 4 and not any(p.use_smooth for p in screen.polygons)  # flat shaded
    assert np.abs(np.sum(normals[1:] * normals[:-1], axis=1)).max() < 1e-5  # 90-degree creases
    assert model.triangle_count <= 25_000


def _glossy_floor(bpy, scene, model, ctx, cams):
    floor = model.materials.names.index("Glossy Floor")
    assert 0.15 <= model.materials.roughness[floor] <= 0.3
    assert model.materials.metallic[floor] == 0.0
    assert model.materials.specular[floor] == pytest.approx(0.5)
    (light,) = range(len(model.lights))
    assert model.lights.kind[light] == AREA
    coloured = {model.materials.names[m] for m in np.unique(model.material_index)
                if model.materials.specular[m] == 0 and np.ptp(model.materials.base_color[m]) > 0.3}
    assert len(coloured) >= 3
    for cam in (cams[0], cams[-1]):  # the floor is a good part of the picture, seen at a slant
        hits, _, _ = _first_hits(ctx, cam)
        assert (model.material_index[hits.prim[hits.hit]] == floor).mean() > 0.2


def _disocclusion(bpy, scene, model, ctx, cams):
    column = _verts(scene.objects["Column"]).mean(axis=0)
    assert np.linalg.norm((column - _eye(model, cams[0]))[:2]) < 1.5  # close to the camera
    tiles = sum(len(o.data.polygons) for o in scene.objects if o.name.startswith("Tiles")) // 6
    assert tiles >= 50
    # the last frame sees much that the first one's eye did not (the column hid it)
    hits, o, d = _first_hits(ctx, cams[-1])
    ok = hits.hit
    points = (o + hits.t[:, None] * d)[ok] + model.origin
    hidden = ~_visible(ctx, model, points, _eye(model, cams[0]))
    assert hidden.mean() > 0.1


def _fast_orbit(bpy, scene, model, ctx, cams):
    assert CASES["fast_orbit"]["motion"] == {"kind": "orbit", "degrees": 90.0, "frames": 10}
    lo, hi = model.bounds()
    for cam in cams:  # inside the room all the way
        eye = np.linalg.inv(cam.view_matrix)[:3, 3]
        assert np.all(eye > np.asarray(lo) + 0.05) and np.all(eye < np.asarray(hi) - 0.05)


def _zoom(bpy, scene, model, ctx, cams):
    assert CASES["zoom"]["motion"]["kind"] == "zoom"
    assert cams[-1].projection_matrix[0, 0] == pytest.approx(2.0 * cams[0].projection_matrix[0, 0])
    assert np.array_equal(cams[-1].view_matrix, cams[0].view_matrix)  # the eye stays


def _small_source(bpy, scene, model, ctx, cams):
    assert len(model.lights) == 1 and model.lights.kind[0] == SPOT
    assert not model.materials.emission[np.unique(model.material_index)].any()
    # the cone falls on a small patch: rays along its axis and its edge hit within 0.5 m of each other
    axis = model.lights.direction[0].astype(np.float64)
    u = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    half = model.lights.spot_size[0] / 2.0
    phi = np.linspace(0.0, 2.0 * np.pi, 16, endpoint=False)
    edge = math.cos(half) * axis + math.sin(half) * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v)
    dirs = np.vstack([axis, edge]).astype(np.float32)
    hits = ctx.tracer.intersect(np.repeat(model.lights.position[:1], len(dirs), axis=0), dirs)
    assert hits.hit.all()
    points = model.lights.position[0] + hits.t[:, None] * dirs
    assert np.linalg.norm(points[1:] - points[0], axis=1).max() < 0.5


def _emissive_mesh(bpy, scene, model, ctx, cams):
    assert not _bpy_lights(scene) and len(model.lights) == 0  # no lamp ...
    used = np.unique(model.material_index)
    assert model.materials.emission[used].max() > 0  # ... an emissive material lights the room


def _sun_window(bpy, scene, model, ctx, cams):
    assert len(model.lights) == 1 and model.lights.kind[0] == SUN
    assert not model.materials.emission[np.unique(model.material_index)].any()
    # a window: some of the floor sees the sun (the patch), most of it does not (the grid keeps 0.25 m
    # from the bounds: out of the walls, however thick)
    lo, hi = (np.asarray(b, np.float64) for b in model.bounds())
    gx, gy = np.meshgrid(np.linspace(lo[0] + 0.25, hi[0] - 0.25, 48), np.linspace(lo[1] + 0.25, hi[1] - 0.25, 48))
    floor = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, lo[2] + 1e-3)], axis=1).astype(np.float32)
    to_sun = np.broadcast_to(-model.lights.direction[0], floor.shape).astype(np.float32)
    lit = ~ctx.tracer.occluded(floor, to_sun, np.full(len(floor), 1e4, np.float32))
    assert 0.0 < lit.mean() < 0.5


FACTS = {"thin_wall": _thin_wall, "crevice": _crevice, "curvature": _curvature, "glossy_floor": _glossy_floor,
         "disocclusion": _disocclusion, "fast_orbit": _fast_orbit, "zoom": _zoom, "small_source": _small_source,
         "emissive_mesh": _emissive_mesh, "sun_window": _sun_window}


def test_every_case_has_its_facts():
    assert set(FACTS) == set(CASES)
    assert tuple(sample_scenes.STRESS_SCENES) == tuple("stress_" + c for c in CASES)


@pytest.mark.parametrize("name", sample_scenes.STRESS_SCENES)
def test_builds_exports_and_provokes_its_failure(factory, name):
    bpy = factory
    scene, model, ctx, cams = _built(bpy, name)
    assert scene.get("ilv_scene_name") == name
    assert (scene.render.resolution_x, scene.render.resolution_y) == RESOLUTION
    assert scene.render.engine == "CYCLES" and scene.camera is not None
    assert model.camera is not None and (model.camera.width, model.camera.height) == RESOLUTION
    assert 0 < model.triangle_count <= (25_000 if name == "stress_curvature" else 5_000)
    assert not model.messages, model.messages
    assert len(cams) == motion_of(name)["frames"]
    FACTS[case_of(name)](bpy, scene, model, ctx, cams)


@pytest.mark.parametrize("name", sample_scenes.STRESS_SCENES)
def test_camera_path_sees_the_scene(factory, name):
    _, _, ctx, cams = _built(factory, name)
    for cam in (cams[0], cams[-1]):
        hits, _, _ = _first_hits(ctx, cam)
        assert hits.hit.mean() >= 0.5


@pytest.mark.parametrize("name", sample_scenes.STRESS_SCENES)
def test_core_f12_is_finite_and_lit(factory, name):
    _, model, ctx, _ = _built(factory, name)
    means = {}
    for method in methods.METHODS:
        result, _ = methods.render(ctx, model.camera, TINY, method, ilv_settings=TINY_ILV)
        image = result.combined
        assert image.shape[:2] == RESOLUTION[::-1] and np.isfinite(image).all(), method
        means[method] = float(image.mean())
    assert means["rt"] > 0.02, means  # the scenes' Cycles means are 0.1-0.5
    assert 0.33 < means["ilv"] / means["rt"] < 3.0, means  # the cache lights it as the ray tracer does
