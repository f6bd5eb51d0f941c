"""Lights in Cycles' units, through next-event estimation on a horizontal diffuse plane.

The receiver is a large plane at z = 0 (albedo 0.5, specular 0: exactly Lambertian), shaded at
the origin and seen from above, so the outgoing radiance is 0.5/pi * E for an irradiance E.
Stochastic estimates are means over independent shading points (each with stratified light
samples) compared within 5 standard errors.
"""
import numpy as np
import pytest

from core_util import build, mc_close, quad, surface_below
from ilv_engine.integrator import direct_light
from ilv_engine.scene import AREA, ELLIPSE, POINT, RECTANGLE, SPOT, SUN, SceneModel

ALBEDO = 0.5
RHO_PI = ALBEDO / np.pi


def plane_scene(half=50.0):
    sc = SceneModel()
    m = sc.materials.add("floor", base_color=(ALBEDO,) * 3, specular=0.0, roughness=0.5)
    sc.add_mesh(quad((0, 0, 0), (half, 0, 0), (0, half, 0)), m, name="Floor")
    return sc


def shade(sc, n=1, k=1, point=(0.0, 0.0, 0.0), seed=0):
    ctx = build(sc)
    s = surface_below(ctx, np.tile(np.asarray(point, np.float32), (n, 1)))
    out = direct_light(ctx, s, np.random.default_rng(seed), samples_per_light=k)
    assert out.shape == (n, 3)
    return out


def square_irradiance_numeric(L, side, h, g=1000):
    """E at the foot of a centred square emitter of radiance L, side ``side``, at height h (midpoint rule)."""
    x = (np.arange(g) + 0.5) / g * side - side / 2
    xx, yy = np.meshgrid(x, x)
    d2 = xx * xx + yy * yy + h * h
    return L * np.sum(h * h / d2 ** 2) * (side / g) ** 2  # L cos cos / d^2 dA


def square_irradiance_analytic(L, side, h):
    """Four corner form factors to a parallel rectangle (a = b = side/2)."""
    a = side / 2 / h
    s = np.sqrt(1 + a * a)
    f = (a / s * np.arctan(a / s)) * 2 / (2 * np.pi)
    return 4 * np.pi * L * f


def test_square_formulas_agree():
    for side, h in ((1.0, 2.0), (4.0, 1.0)):
        assert abs(square_irradiance_numeric(1.0, side, h) / square_irradiance_analytic(1.0, side, h) - 1) < 1e-5


@pytest.mark.parametrize("h,power", [(2.0, 100.0), (0.5, 7.0)])
def test_point_light_radius_zero(h, power):
    sc = plane_scene()
    sc.lights.add(POINT, position=(0, 0, h), power=(power,) * 3, radius=0.0)
    out = shade(sc)
    np.testing.assert_allclose(out[0], RHO_PI * power / (4 * np.pi * h * h), rtol=1e-5)


def test_point_light_off_axis_cosine_and_inverse_square():
    sc = plane_scene()
    sc.lights.add(POINT, position=(0, 0, 2.0), power=(100.0,) * 3, radius=0.0)
    x = 1.5
    out = shade(sc, point=(x, 0, 0))
    d2 = x * x + 4.0
    np.testing.assert_allclose(out[0], RHO_PI * 100 / (4 * np.pi * d2) * (2.0 / np.sqrt(d2)), rtol=1e-5)


def test_point_light_colour_and_below_horizon():
    sc = plane_scene()
    sc.lights.add(POINT, position=(0, 0, 1.0), power=(10.0, 20.0, 40.0), radius=0.0)
    sc.lights.add(POINT, position=(3, 0, -1.0), power=(1000.0,) * 3, radius=0.0)  # under the floor
    out = shade(sc)
    np.testing.assert_allclose(out[0], RHO_PI * np.array([10, 20, 40]) / (4 * np.pi), rtol=1e-5)


def test_sphere_light_no_soft_falloff():
    h, r, P = 2.0, 0.5, 100.0
    sc = plane_scene()
    sc.lights.add(POINT, position=(0, 0, h), power=(P,) * 3, radius=r, soft_falloff=False)
    out = shade(sc, n=400, k=4)
    L = P / (4 * np.pi * np.pi * r * r)
    mc_close(out[:, 0], RHO_PI * np.pi * L * (r / h) ** 2)


def test_point_light_soft_falloff_disk():
    h, r, P = 2.0, 1.0, 100.0
    sc = plane_scene()
    sc.lights.add(POINT, position=(0, 0, h), power=(P,) * 3, radius=r, soft_falloff=True)
    out = shade(sc, n=400, k=4)
    expected = RHO_PI * P / (4 * np.pi * (h * h + r * r))
    mc_close(out[:, 0], expected)
    # distinguishable from the sphere / point value P/(4 pi h^2) (20 % higher)
    assert out[:, 0].mean() < 0.9 * RHO_PI * P / (4 * np.pi * h * h)


def spot_scene(h, size, blend, P=100.0):
    sc = plane_scene()
    sc.lights.add(SPOT, position=(0, 0, h), direction=(0, 0, -1), power=(P,) * 3, radius=0.0,
                  spot_size=size, spot_blend=blend)
    return sc


def test_spot_centre_equals_point_light():
    h, P = 2.0, 100.0
    out = shade(spot_scene(h, np.radians(60), 0.15, P))
    np.testing.assert_allclose(out[0], RHO_PI * P / (4 * np.pi * h * h), rtol=1e-5)


def test_spot_outside_cone_is_dark():
    h = 2.0
    x = h * np.tan(np.radians(45))  # 45 deg off the axis, cone half angle 30 deg
    out = shade(spot_scene(h, np.radians(60), 0.15), point=(x, 0, 0))
    np.testing.assert_array_equal(out, 0.0)


def test_spot_blend_zero_is_a_hard_edge():
    h, P = 2.0, 100.0
    half = np.radians(30)
    sc = spot_scene(h, 2 * half, 0.0, P)
    for ang, inside in ((half - 0.01, True), (half + 0.01, False)):
        x = h * np.tan(ang)
        out = shade(sc, point=(x, 0, 0))
        d2 = x * x + h * h
        full = RHO_PI * P / (4 * np.pi * d2) * h / np.sqrt(d2)
        np.testing.assert_allclose(out[0], full if inside else 0.0, rtol=1e-5)


def test_spot_blend_smoothstep():
    h, P, blend = 2.0, 100.0, 0.5
    half = np.radians(30)
    sc = spot_scene(h, 2 * half, blend, P)
    ang = np.radians(25)
    x = h * np.tan(ang)
    out = shade(sc, point=(x, 0, 0))
    t = (np.cos(ang) - np.cos(half)) / ((1 - np.cos(half)) * blend)
    t = min(max(t, 0.0), 1.0)
    att = t * t * (3 - 2 * t)
    assert 0.05 < att < 0.95
    d2 = x * x + h * h
    np.testing.assert_allclose(out[0], RHO_PI * P / (4 * np.pi * d2) * h / np.sqrt(d2) * att, rtol=1e-5)


def test_area_disk_light_facing_down_and_up():
    D, h, P = 1.0, 1.5, 50.0
    R = D / 2
    A = np.pi * D * D / 4
    L = P / (np.pi * A)
    expected = RHO_PI * np.pi * L * R * R / (h * h + R * R)
    sc = plane_scene()
    sc.lights.add(AREA, position=(0, 0, h), direction=(0, 0, -1), power=(P,) * 3, size_u=D, size_v=D, shape=ELLIPSE)
    out = shade(sc, n=400, k=4)
    mc_close(out[:, 0], expected)
    sc = plane_scene()
    sc.lights.add(AREA, position=(0, 0, h), direction=(0, 0, 1), power=(P,) * 3, size_u=D, size_v=D, shape=ELLIPSE)
    np.testing.assert_array_equal(shade(sc, n=50, k=4), 0.0)  # one-sided


def test_area_square_light_numerical_integration():
    side, h, P = 2.0, 1.0, 40.0
    L = P / (np.pi * side * side)
    sc = plane_scene()
    sc.lights.add(AREA, position=(0, 0, h), direction=(0, 0, -1), power=(P,) * 3, size_u=side, size_v=side,
                  shape=RECTANGLE)
    out = shade(sc, n=400, k=16)
    mc_close(out[:, 0], RHO_PI * square_irradiance_numeric(L, side, h))


def test_area_rectangle_rotated_axes():
    """A 2 x 0.5 rectangle turned 90 degrees about Z gives the same irradiance at its foot."""
    h, P = 1.0, 10.0
    vals = []
    for au, av in (((1, 0, 0), (0, 1, 0)), ((0, 1, 0), (-1, 0, 0))):
        sc = plane_scene()
        sc.lights.add(AREA, position=(0, 0, h), direction=(0, 0, -1), power=(P,) * 3, size_u=2.0, size_v=0.5,
                      axis_u=au, axis_v=av, shape=RECTANGLE)
        vals.append(shade(sc, n=300, k=16)[:, 0])
    # reference: midpoint rule over the 2 x 0.5 rectangle
    g = 800
    x = (np.arange(g) + 0.5) / g * 2 - 1
    y = (np.arange(g) + 0.5) / g * 0.5 - 0.25
    xx, yy = np.meshgrid(x, y)
    E = P / (np.pi * 1.0) * np.sum(h * h / (xx * xx + yy * yy + h * h) ** 2) * (2 / g) * (0.5 / g)
    for v in vals:
        mc_close(v, RHO_PI * E)


@pytest.mark.parametrize("tilt_deg", [0.0, 40.0])
def test_sun_sharp(tilt_deg):
    S = 3.0
    t = np.radians(tilt_deg)
    sc = plane_scene()
    sc.lights.add(SUN, direction=(np.sin(t), 0, -np.cos(t)), power=(S,) * 3, angle=0.0)
    out = shade(sc)
    np.testing.assert_allclose(out[0], RHO_PI * S * np.cos(t), rtol=1e-5)


@pytest.mark.parametrize("tilt_deg", [0.0, 40.0])
def test_sun_with_angle(tilt_deg):
    S = 3.0
    t = np.radians(tilt_deg)
    sc = plane_scene()
    sc.lights.add(SUN, direction=(np.sin(t), 0, -np.cos(t)), power=(S,) * 3, angle=np.radians(10))
    out = shade(sc, n=300, k=4)
    mc_close(out[:, 0], RHO_PI * S * np.cos(t))


@pytest.mark.parametrize("side,h", [(8.0, 3.0), (2.0, 1.5), (1.0, 0.5)])
def test_emissive_quad_analytic(side, h):
    Le = 3.0
    sc = plane_scene()
    lamp = sc.materials.add("lamp", base_color=(0, 0, 0), emission=(Le,) * 3, specular=0.0)
    sc.add_mesh(quad((0, 0, h), (side / 2, 0, 0), (0, side / 2, 0)), lamp, name="Lamp")
    out = shade(sc, n=400, k=16)
    mc_close(out[:, 0], RHO_PI * square_irradiance_analytic(Le, side, h))
    # two-sided: the same quad with its triangles wound the other way gives the same light
    sc = plane_scene()
    lamp = sc.materials.add("lamp", base_color=(0, 0, 0), emission=(Le,) * 3, specular=0.0)
    sc.add_mesh(quad((0, 0, h), (0, side / 2, 0), (side / 2, 0, 0)), lamp, name="Lamp")
    mc_close(shade(sc, n=400, k=16)[:, 0], RHO_PI * square_irradiance_analytic(Le, side, h))


def test_emissive_quad_translation_invariant():
    """The same plane and lamp moved 100 m away from the world origin light the point the same way."""
    side, h, Le = 8.0, 3.0, 3.0
    shift = np.array([100.0, 100.0, 0.0])
    sc = SceneModel()
    m = sc.materials.add("floor", base_color=(ALBEDO,) * 3, specular=0.0, roughness=0.5)
    sc.add_mesh(quad(shift, (50, 0, 0), (0, 50, 0)), m, name="Floor")
    lamp = sc.materials.add("lamp", base_color=(0, 0, 0), emission=(Le,) * 3, specular=0.0)
    sc.add_mesh(quad(shift + (0, 0, h), (side / 2, 0, 0), (0, side / 2, 0)), lamp, name="Lamp")
    out = shade(sc, n=400, k=16, point=shift)
    mc_close(out[:, 0], RHO_PI * square_irradiance_analytic(Le, side, h))


def test_emissive_quad_occluded_by_blocker():
    sc = plane_scene()
    lamp = sc.materials.add("lamp", base_color=(0, 0, 0), emission=(3.0,) * 3, specular=0.0)
    sc.add_mesh(quad((0, 0, 1.0), (1, 0, 0), (0, 1, 0)), lamp, name="Lamp")
    sc.add_mesh(quad((0, 0, 0.5), (5, 0, 0), (0, 5, 0)), 0, name="Blocker")
    np.testing.assert_array_equal(shade(sc, n=50, k=4), 0.0)


def test_zero_power_lights_are_dropped():
    sc = plane_scene()
    sc.lights.add(POINT, position=(0, 0, 1), power=(0, 0, 0))
    sc.lights.add(POINT, position=(0, 0, 1), power=(1, 1, 1))
    ctx = build(sc)
    assert ctx.lights.ids == [1]


# -- lights hit by rays ---------------------------------------------------------------------
def light_set(add):
    sc = SceneModel()
    add(sc.lights)
    return build(sc).lights


def rays_to(targets, origin=(0, 0, 0)):
    o = np.tile(np.asarray(origin, np.float32), (len(targets), 1))
    d = np.asarray(targets, np.float32) - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return o, d.astype(np.float32)


def test_intersect_sphere_light():
    P, r = 50.0, 1.0
    L = P / (4 * np.pi * np.pi * r * r)
    for visible in (False, True):
        ls = light_set(lambda lt: lt.add(POINT, position=(0, 0, 5), power=(P,) * 3, radius=r, soft_falloff=False,
                                         camera_visible=visible))
        o, d = rays_to([(0, 0, 5), (0.9, 0, 5), (1.6, 0, 5), (0, 0, -5)])
        inf = np.full(4, np.inf, np.float32)
        out = ls.intersect(o, d, inf)
        np.testing.assert_allclose(out[:, 0], [L, L, 0, 0], rtol=1e-5)
        # blocked by geometry in front of it
        np.testing.assert_array_equal(ls.intersect(o, d, np.full(4, 3.0, np.float32)), 0.0)
        # camera rays see it only when its camera visibility is on
        cam = ls.intersect(o, d, inf, camera_ray=True)
        np.testing.assert_allclose(cam[:, 0], [L, L, 0, 0] if visible else [0, 0, 0, 0], rtol=1e-5)


def test_intersect_soft_falloff_disk():
    P, r = 50.0, 1.0
    L = P / (4 * np.pi * np.pi * r * r)
    ls = light_set(lambda lt: lt.add(POINT, position=(0, 0, 5), power=(P,) * 3, radius=r, soft_falloff=True))
    o, d = rays_to([(0, 0, 5), (0.95, 0, 5), (0, -0.95, 5), (1.05, 0, 5)])
    out = ls.intersect(o, d, np.full(4, np.inf, np.float32))
    np.testing.assert_allclose(out[:, 0], [L, L, L, 0], rtol=1e-5)


def test_intersect_area_lights_one_sided_and_additive():
    P = 20.0
    D = 2.0
    L_disk = P / (np.pi * np.pi * D * D / 4)
    L_rect = P / (np.pi * 2.0 * 1.0)

    def add(lt):
        lt.add(AREA, position=(0, 0, 5), direction=(0, 0, -1), power=(P,) * 3, size_u=D, size_v=D, shape=ELLIPSE)
        lt.add(AREA, position=(0, 0, 7), direction=(0, 0, -1), power=(P,) * 3, size_u=2.0, size_v=1.0,
               shape=RECTANGLE)

    ls = light_set(add)
    inf = np.full(1, np.inf, np.float32)
    o, d = rays_to([(0, 0, 1)])
    np.testing.assert_allclose(ls.intersect(o, d, inf)[0], L_disk + L_rect, rtol=1e-5)  # both, added
    np.testing.assert_allclose(ls.intersect(o, d, np.full(1, 6.0, np.float32))[0], L_disk, rtol=1e-5)
    # outside the disk (r = 1 at z = 5) but inside the rectangle (|x| <= 1 at z = 7)
    o, d = rays_to([(1.05, 0, 5)])  # x = 1.05 at z = 5 (r = 1), 1.47 at z = 7 (|x| <= 1): misses both
    np.testing.assert_array_equal(ls.intersect(o, d, inf), 0.0)
    o, d = rays_to([(0.8, 0.4, 5)])  # z=5: r = 0.894 < 1 (disk); z=7: (1.12, 0.56) outside the rectangle
    np.testing.assert_allclose(ls.intersect(o, d, inf)[0], L_disk, rtol=1e-5)
    o, d = rays_to([(0.9, 0.45, 7)])  # z=5: (0.643, 0.321) in the disk; z=7: inside the 2 x 1 rectangle
    np.testing.assert_allclose(ls.intersect(o, d, inf)[0], L_disk + L_rect, rtol=1e-5)
    # from above, looking down at the backs: nothing
    o, d = rays_to([(0, 0, 0)], origin=(0, 0, 10))
    np.testing.assert_array_equal(ls.intersect(o, d, inf), 0.0)
    # hidden from camera rays (camera visibility off)
    o, d = rays_to([(0, 0, 1)])
    np.testing.assert_array_equal(ls.intersect(o, d, inf, camera_ray=True), 0.0)
