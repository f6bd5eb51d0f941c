"""Light leaks through a thin wall (section 4.2.1: |AB| < d_avg_B "to avoid light escape").

A floor (z = 0, x in [-2, 2], y in [-1, 1]) and a ceiling (z = 1) over both halves, split at x = 0 by
a zero-thickness, two-sided wall from floor to ceiling across the whole room. A point light on the
+x side only. The -x half receives no light at all (the room is open only at y = +-1, onto a black
world), so the RT indirect light on the dark floor is exactly 0, while the lit floor near the wall
has about 2 (white, albedo 0.8). A record computed on the lit side must never be valid on the
dark side: its validity sphere has to stop at the wall.
"""
import numpy as np
import pytest

from core_util import build, quad, surface_below
from ilv_engine import methods
from ilv_engine.ilv import ILVCache, ILVSettings
from ilv_engine.ilv.records import luminance_gradient
from ilv_engine.ilv.criteria import spatial_weight
from ilv_engine.integrator import gather_cells, indirect_gather
from ilv_engine.sampling import luminance
from ilv_engine.scene import POINT, Camera, SceneModel
from ilv_engine.settings import RenderSettings

DARK_X = np.array([-0.01, -0.03, -0.06, -0.1])
DARK_Y = np.linspace(-0.8, 0.8, 17)


@pytest.fixture(scope="module")
def ctx():
    sc = SceneModel()
    m = sc.materials.add("white", base_color=(0.8, 0.8, 0.8), specular=0.0)
    sc.add_mesh(quad((0, 0, 0), (2, 0, 0), (0, 1, 0)), m, name="Floor")
    sc.add_mesh(quad((0, 0, 1), (0, 1, 0), (2, 0, 0)), m, name="Ceiling")
    sc.add_mesh(quad((0, 0, 0.5), (0, 1, 0), (0, 0, 0.5)), m, name="Wall")
    sc.lights.add(POINT, position=(1.0, 0.0, 0.5), power=(100.0,) * 3, radius=0.0)
    return build(sc)


def dark_points():
    return np.array([(x, y, 0.0) for x in DARK_X for y in DARK_Y])


def rt_indirect(ctx, pts, seed=0):
    """RT's Lind at floor points with a 64 x 128 gather (the reference)."""
    s = surface_below(ctx, pts)
    st = RenderSettings(gather_m=64, gather_n=128, threads=1)
    u1, u2 = gather_cells(st, np.zeros(len(pts), np.int64), 1, np.random.default_rng(seed))
    lind, _ = indirect_gather(ctx, st, s, u1, u2, np.random.default_rng(seed + 1), None)
    return lind


def leaking_records(cache, pts):
    """Records from the lit side (x > 0) with a positive weight at floor points pts, brute force."""
    s = surface_below(cache.ctx, pts)
    rec = cache.records
    n, m = len(pts), len(rec)
    q, r = np.repeat(np.arange(n), m), np.tile(np.arange(m), n)
    w = spatial_weight(cache.settings.criteria, s.p[q], s.ns[q], rec.position[r], rec.normal[r], rec.radius[r],
                       rec.d_avg[r], np.linalg.norm(luminance_gradient(rec.gradient[r]), axis=1),
                       luminance(rec.irradiance[r]), rec.wall[r])
    bad = (w > 0) & (rec.position[r, 0] > 0)
    lit = np.unique(r[bad])
    return lit, np.unique(q[bad]), s


def describe(cache, lit):
    rec = cache.records
    rows = [f"x_B=({rec.position[i, 0]:.3f}, {rec.position[i, 1]:.3f}, {rec.position[i, 2]:.3f}) "
            f"r_B={rec.radius[i]:.3f} d_avg={rec.d_avg[i]:.3f}" for i in lit[:6]]
    return "; ".join(rows)


def test_reference_dark_side_is_dark(ctx):
    dark = rt_indirect(ctx, dark_points()[::7])
    lit = rt_indirect(ctx, dark_points()[::7] * [-1, 1, 1])
    np.testing.assert_array_equal(dark, 0.0)
    assert lit.mean() > 1.5


def test_lit_records_do_not_cross_the_wall(ctx):
    """Records made on a grid of both halves (no camera, so radii are bounded by the gather's distances only)."""
    cache = ILVCache(ctx, RenderSettings(threads=1), ILVSettings())
    xs = np.concatenate([np.linspace(0.02, 1.9, 12), -np.linspace(0.02, 1.9, 12)])
    grid = np.array([(x, y, 0.0) for x in xs for y in np.linspace(-0.9, 0.9, 7)])
    cache.create(surface_below(ctx, grid), np.random.default_rng(5))
    lit, where, _ = leaking_records(cache, dark_points())
    assert len(lit) == 0, (f"{len(lit)} lit-side records valid at {len(where)} of {len(dark_points())} dark "
                           f"floor points: {describe(cache, lit)}")


def test_render_dark_side_near_the_wall(ctx):
    """After an ILV render, no lit record is valid on the dark floor near the wall, and the cache's Lind
    there (records created where too few are valid, as in a render) is close to the RT's 0, not the lit level."""
    cam = Camera.look_at((0, -2.5, 2.0), (0, 0, 0.2), fov_deg=60, width=32, height=32)
    st = RenderSettings(pixel_samples=1, light_samples=1, threads=1, seed=1, tile_size=32, gather_m=16,
                        gather_n=32)
    _, cache = methods.render(ctx, cam, st, "ilv", ilv_settings=ILVSettings(gather_m=16, gather_n=32))
    pts = dark_points()
    lit, where, s = leaking_records(cache, pts)
    lind, _, _ = cache.indirect(s, np.zeros(len(pts), np.int64), np.random.default_rng(9))
    lit_level = rt_indirect(ctx, pts[::7] * [-1, 1, 1]).mean()
    worst = np.abs(lind).max()
    assert len(lit) == 0 and worst <= 0.02 * lit_level, (
        f"{len(lit)} lit-side records valid at {len(where)} of {len(pts)} dark points ({describe(cache, lit)}); "
        f"ILV Lind on the dark side: max {worst:.3f}, mean {np.abs(lind).mean():.3f}; RT 0; "
        f"lit side {lit_level:.3f}")
