"""Ray differentials through mirror and glass chains (integrator/differentials.py, issue 15) and the
ILV records they size: closed forms (a flat mirror, a glass slab), finite differences through
curved mirrors and glass, and the records seen through them."""
from __future__ import annotations

import numpy as np
import pytest

from core_util import build, quad, smooth_sphere
from ilv_engine.camera import generate_rays
from ilv_engine.ilv import ILVCache, ILVSettings
from ilv_engine.ilv.records import pixel_footprint
from ilv_engine.integrator import COMPONENTS, camera_chain, pixel_differentials, subset_of
from ilv_engine.scene import Camera, SceneModel
from ilv_engine.settings import RenderSettings


class Refract:
    """An rng whose uniforms are all 0.999: glass always refracts (its Fresnel weight is below)."""

    def random(self, n):
        return np.full(n, 0.999)


def chain(ctx, camera, fx, fy, rng=None):
    """The shading points of the camera rays through (fx, fy), with their footprints."""
    fx, fy = np.asarray(fx, np.float64), np.asarray(fy, np.float64)
    o, d = generate_rays(camera, fx, fy)
    n = len(fx)
    out = {c: np.zeros((n, 3)) for c in COMPONENTS}
    st = RenderSettings(pixel_samples=1, seed=1, threads=1)
    return camera_chain(ctx, st, o, d, np.arange(n), np.zeros(n, np.int64), np.ones(n, np.float32), out,
                        rng or Refract(), None, differentials=pixel_differentials(camera, fx, fy, o, d))


def per_unit(camera):
    return 2.0 / (abs(camera.projection_matrix[1, 1]) * camera.height)


def test_a_flat_mirror_gives_the_footprint_of_the_whole_path():
    """Through a flat mirror a pixel's beam is as wide as the direct view's at the unfolded path's
    length (the camera's mirror image sees the wall directly)."""
    sc = SceneModel()
    mirror = sc.materials.add("mirror", base_color=(1, 1, 1), metallic=1.0, roughness=0.0)
    wall = sc.materials.add("wall", base_color=(0.5, 0.5, 0.5))
    sc.add_mesh(quad((0, 0, 0), (10, 0, 0), (0, 10, 0)), mirror)        # z = 0, facing +z
    sc.add_mesh(quad((0, 3, 0), (0, 0, 10), (10, 0, 0)), wall)           # y = 3, facing -y
    ctx = build(sc)
    cam = Camera.look_at((0, -1, 2), (0, 0, 0), fov_deg=20, width=65, height=65)
    sp = chain(ctx, cam, [32.5], [32.5])
    assert len(sp.pixel) == 1 and sp.tag[0] == 1
    length = np.sqrt(5) + 3 * np.sqrt(5)  # eye -> mirror -> wall (y = 3 along (0, 1, 2) / sqrt 5)
    np.testing.assert_allclose(sp.surface.footprint[0], length * per_unit(cam), rtol=2e-3)
    # seen directly the same wall point has no such beam: NaN says "the camera's pixel"
    direct = chain(ctx, Camera.look_at((0, 0, 1), (0, 3, 1), fov_deg=20, width=65, height=65), [32.5], [32.5])
    assert np.isnan(direct.surface.footprint).all()


def test_a_glass_slab_shortens_the_beam_by_the_ior():
    """Straight down through a slab 2.5 thick (IOR 1.5) onto a floor: the beam spreads 1/1.5 as fast
    in the glass (paraxial), so its width is that of a path 2 + 2.5 / 1.5 + 0.5 long, not 5."""
    sc = SceneModel()
    glass = sc.materials.add("glass", base_color=(1, 1, 1), transmission=1.0, ior=1.5, roughness=0.0)
    floor = sc.materials.add("floor", base_color=(0.5, 0.5, 0.5))
    sc.add_mesh(quad((0, 0, 3.0), (5, 0, 0), (0, 5, 0)), glass)   # top, normal +z
    sc.add_mesh(quad((0, 0, 0.5), (0, 5, 0), (5, 0, 0)), glass)   # bottom, normal -z
    sc.add_mesh(quad((0, 0, 0.0), (5, 0, 0), (0, 5, 0)), floor)
    ctx = build(sc)
    cam = Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), fov_deg=10, width=65, height=65)
    sp = chain(ctx, cam, [32.5], [32.5])
    assert len(sp.pixel) == 1 and sp.tag[0] == 2 and abs(sp.surface.p[0, 2]) < 1e-4
    np.testing.assert_allclose(sp.surface.footprint[0], (2 + 2.5 / 1.5 + 0.5) * per_unit(cam), rtol=2e-3)


@pytest.mark.parametrize("kind", ["mirror", "glass"])
def test_curved_chains_match_finite_differences(kind):
    """Through a smooth mirror ball (reflection) or glass ball (two refractions), the footprint at the
    wall beyond is the one the neighbouring rays make: sqrt(|(dP/dx x dP/dy) . D|) from hit points of
    rays 1/50 pixel apart. A flat-interface answer (the unfolded path) is far off in both cases."""
    sc = SceneModel()
    if kind == "mirror":
        ball = sc.materials.add("ball", base_color=(1, 1, 1), metallic=1.0, roughness=0.0)
        eye, target, wall_center = (0.3, -5, 0.4), (0.3, 0, 0.4), (0, -8, 0)
    else:
        ball = sc.materials.add("ball", base_color=(1, 1, 1), transmission=1.0, ior=1.5, roughness=0.0)
        eye, target, wall_center = (0.3, -5, 0.4), (0.3, 0, 0.4), (0, 6, 0)
    tris, nrm = smooth_sphere((0, 0, 0), 1.0)
    sc.add_mesh(tris, ball, normals=nrm)
    wall = sc.materials.add("wall", base_color=(0.5, 0.5, 0.5))
    sc.add_mesh(quad(wall_center, (20, 0, 0), (0, 0, 20)), wall)
    ctx = build(sc)
    cam = Camera.look_at(eye, target, fov_deg=20, width=65, height=65)
    eps = 0.02
    x, y = 32.5 + np.array([0.0, eps, 0.0]), 32.5 + np.array([0.0, 0.0, eps])
    sp = chain(ctx, cam, x, y)
    assert sorted(sp.pixel.tolist()) == [0, 1, 2] and (sp.tag == (1 if kind == "mirror" else 2)).all()
    p = sp.surface.p[np.argsort(sp.pixel)].astype(np.float64)
    dpx, dpy = (p[1] - p[0]) / eps, (p[2] - p[0]) / eps
    d = -sp.surface.wo[np.argsort(sp.pixel)][0].astype(np.float64)
    expected = np.sqrt(abs(np.cross(dpx, dpy) @ d))
    got = sp.surface.footprint[np.argsort(sp.pixel)][0]
    np.testing.assert_allclose(got, expected, rtol=0.03)
    # the unfolded path length's footprint differs by far more than the tolerance
    path = np.linalg.norm(np.asarray(target) - np.asarray(eye)) + 3.0
    assert abs(path * per_unit(cam) / expected - 1) > 0.2


def test_records_seen_in_a_mirror_behind_the_camera_have_a_surfaces_size():
    """A wall behind the camera, seen in a mirror: its records were sized by the camera's pixel at
    a depth <= 0 (1e-6 of a pixel: 8,600 records for 65,000 pixels on Sphere Flake 1). Now their
    radii come from the beam's footprint (and the scene's bounds): at least min_radius of the
    diagonal, and the direct view's pixel size of such a point is inf (no pixel bound)."""
    sc = SceneModel()
    mirror = sc.materials.add("mirror", base_color=(1, 1, 1), metallic=1.0, roughness=0.0)
    wall = sc.materials.add("wall", base_color=(0.5, 0.5, 0.5))
    lamp = sc.materials.add("lamp", base_color=(0, 0, 0), emission=(5, 5, 5), specular=0.0)
    sc.add_mesh(quad((0, 4, 0), (0, 0, 3), (3, 0, 0)), mirror)     # y = 4, facing -y
    sc.add_mesh(quad((0, -4, 0), (3, 0, 0), (0, 0, 3)), wall)      # y = -4, facing +y (behind the camera)
    sc.add_mesh(quad((0, 0, -3), (3, 0, 0), (0, 4, 0)), wall)      # a floor
    sc.add_mesh(quad((0, 0, 2.9), (0, 1, 0), (1, 0, 0)), lamp)
    ctx = build(sc)
    cam = Camera.look_at((0, 0, 0), (0, 4, 0), fov_deg=30, width=32, height=32)
    assert np.isinf(pixel_footprint(cam, np.array([[0.0, -4.0, 0.0]])))[0]
    st = RenderSettings(pixel_samples=1, gather_m=4, gather_n=8, light_samples=1, seed=3, threads=1)
    settings = ILVSettings()
    cache = ILVCache(ctx, st, settings)
    cache.set_camera(cam)
    sp = chain(ctx, cam, np.arange(32) + 0.5, np.full(32, 16.5))
    seen = sp.tag == 1
    assert seen.sum() >= 16
    cache.create(subset_of(sp.surface, np.nonzero(seen)[0]), np.random.default_rng(0))
    r = cache.records.radius
    assert len(r) == seen.sum()
    assert r.min() >= 0.999 * settings.min_radius * cache.diagonal
    # and the beam (about 8 units long through the mirror) bounds them as pixels of the mirror view
    fp = sp.surface.footprint[seen]
    assert np.all(r <= settings.max_radius_pixels * fp * 1.001 + 1e-6)


def test_a_wide_beam_never_makes_a_record_larger_than_its_surface_allows():
    """Seen through a diverging lens a pixel's beam is wide: its 4-pixel lower bound would force a
    record of a quarter of the diagonal where d_avg allows 0.3 (Sphere Flake 3's floor and walls got
    3 % too bright from such records). Through glass the bound stops at the surface's radius; seen
    directly the spacing rule stays."""
    from ilv_engine.ilv.records import validity_radius

    st = ILVSettings()
    d_avg, d_min, kappa = np.array([0.3, 0.3]), np.array([5.0, 5.0]), np.zeros(2)
    wide = np.array([2.0, 2.0])  # 4 pixels of it: 8 units, past the diagonal's quarter
    r, _ = validity_radius(st, d_avg, d_min, kappa, wide, 10.0, through=np.array([True, False]))
    np.testing.assert_allclose(r[0], 0.3)                        # as large as the surface allows
    np.testing.assert_allclose(r[1], st.max_radius * 10.0)       # the direct view's spacing (bounded)
    tiny, _ = validity_radius(st, np.array([1e-4]), np.array([5.0]), np.zeros(1), np.array([2.0]), 10.0,
                              through=np.array([True]))
    np.testing.assert_allclose(tiny, st.min_radius * 10.0)       # never below the diagonal's floor
