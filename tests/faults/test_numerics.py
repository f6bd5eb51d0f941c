"""Issue 19, findings 1 and 2: numbers float32 cannot hold, and geometry far from the origin.

Finding 1 (a very bright light hangs the render): a light's power is clamped to what float32 shading
holds and said so, radiance that is not finite never reaches a pixel, and the ILV cache's cover rounds
end even when its records cover nothing. Finding 2 (far geometry disappears): the zero-area test is
relative to a triangle's own size and float32 spacing, and ray offsets scale with the coordinates
along the normal, so a scene at x = 1e6 renders like at the origin. A hang is the fault of finding 1:
those tests run in their own process with a time bound (``faultlib``); the rest are core renders of
a 16-24 px room, in this process.
"""
import os
import sys

import numpy as np
import pytest

import faultlib
from ilv_engine.imageio import read_rgb
from ilv_engine.integrator import RenderContext
from ilv_engine.methods import render
from ilv_engine.scene import LIGHT_POWER_MAX, POINT, Camera, SceneModel, clean_geometry
from ilv_engine.settings import RenderSettings
from ilv_engine.tracer import Tracer, offset_origin

HANG_S = 180  # a hang detector: each run here takes well under 30 s on a loaded machine
HERE = os.path.dirname(os.path.abspath(__file__))


def box(lo, hi):
    """The 12 triangles of an axis-aligned box (float64, (12, 3, 3))."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    c, h = (lo + hi) / 2, (hi - lo) / 2
    out = []
    for axis in range(3):
        u, v = (axis + 1) % 3, (axis + 2) % 3
        for sign in (-1.0, 1.0):
            e = np.zeros((3, 3))
            e[axis, axis], e[u, u], e[v, v] = sign * h[axis], h[u], h[v]
            f, a, b = c + e[axis], e[u], e[v]
            out += [[f - a - b, f + a - b, f + a + b], [f - a - b, f + a + b, f - a + b]]
    return np.array(out)


def room(shift=0.0, power=400.0, size=20):
    """A 4 x 4 x 3 m room with a block, a point light and a camera inside, moved by ``shift`` in x."""
    s = np.array([shift, 0.0, 0.0])
    scene = SceneModel()
    white = scene.materials.add("White", base_color=(0.7, 0.7, 0.7))
    red = scene.materials.add("Red", base_color=(0.7, 0.1, 0.1))
    scene.add_mesh(box((-2, -2, 0), (2, 2, 3)) + s, white, name="Room")
    scene.add_mesh(box((-0.6, -0.2, 0), (0.4, 0.8, 1.2)) + s, red, name="Block")
    scene.lights.add(POINT, position=np.array([0.3, 0.2, 2.6]) + s, power=(power,) * 3, radius=0.1)
    scene.camera = Camera.look_at(np.array([0.0, -1.9, 1.4]) + s, np.array([0.0, 0.5, 0.9]) + s, fov_deg=80,
                                  width=size, height=size)
    return scene


def fast():
    return RenderSettings().with_(threads=1, pixel_samples=2, gather_m=4, gather_n=8, light_samples=1)


def render_scene(scene, method="rt"):
    result, _ = render(RenderContext.build(scene), scene.camera, fast(), method)
    return result


# --------------------------------------------------------------------------- finding 1

BRIGHT_BUILDER = """
import sys; sys.path.insert(0, {root!r})
from sample_scenes import cornell_box_1
import bpy
def build(resolution=(48, 48)):
    scene = cornell_box_1.build(resolution=resolution)
    for light in bpy.data.lights:
        light.energy = 1e30
    return scene
"""


def test_a_light_of_1e30_w_renders_with_ilv_through_the_cli(tmp_path):
    """Finding 1: Cornell Box 1 with a light of 1e30 W through ``render --method ilv`` ends (it hung
    forever), exits 0 without a traceback, says the power was clamped, and its image is finite."""
    builder = tmp_path / "bright.py"
    builder.write_text(BRIGHT_BUILDER.format(root=faultlib.ROOT))
    out = tmp_path / "bright.exr"
    run = faultlib.cli("render", builder, "--method", "ilv", "--resolution", 48, 48, "--samples", 2,
                       "--gather", 4, 8, "--record-gather", 8, 16, "--out", out, timeout=HANG_S)
    run.assert_clean()
    assert "beyond what float32 shading holds; clamped to" in run.stderr
    img = read_rgb(str(out))
    assert np.isfinite(img).all() and img.mean() > 0


STUCK_RECORDS = """
import sys
sys.path.insert(0, {here!r})
import numpy as np
from ilv_engine.ilv import records
from test_numerics import fast, room
from ilv_engine.integrator import RenderContext
from ilv_engine.methods import render

compute = records.compute
def nan_records(*args, **kwargs):  # every record is NaN: it covers nothing, not even its own point
    fields = compute(*args, **kwargs)
    fields["irradiance"] = np.full_like(fields["irradiance"], np.nan)
    return fields
records.compute = nan_records
scene = room(size=12)
from ilv_engine.ilv import ILVSettings
result, cache = render(RenderContext.build(scene), scene.camera, fast(), "ilv", ilv_settings=ILVSettings(gather_m=4, gather_n=8))
img = result.combined
print("FINITE", bool(np.isfinite(img).all()), "MEAN", float(img.mean()), "DROPPED", cache.stats["records_dropped"])
"""


def test_records_that_cover_nothing_end_the_cover_rounds():
    """Finding 1: when every new record is NaN (it covers nothing, so its points stay uncovered) the
    ILV render still ends: the rounds stop, the records are dropped and counted, and the points get
    the RT fallback, so the image is finite and lit (the loop ran forever)."""
    run = faultlib.run_script(STUCK_RECORDS.format(here=HERE), HANG_S, register=False)
    run.assert_clean()
    line = [ln for ln in run.stdout.splitlines() if ln.startswith("FINITE")][-1].split()
    assert line[1] == "True" and float(line[3]) > 0 and int(line[5]) > 0


def test_a_huge_light_gives_finite_pixels():
    """Finding 1: a point light of 1e39 W (beyond float32) is clamped to ``LIGHT_POWER_MAX``; RT and ILV
    images are finite and lit (RT gave NaN / inf pixels)."""
    scene = room(power=1e39)
    assert np.isfinite(scene.lights.power).all() and scene.lights.power.max() <= np.float32(LIGHT_POWER_MAX)
    for method in ("rt", "ilv"):
        img = render_scene(scene, method).combined
        assert np.isfinite(img).all() and img.mean() > 1e10, method


def test_radiance_that_is_not_finite_is_left_out_and_counted():
    """Finding 1: an emitter at the largest float32 (a material's infinite emission) makes no NaN or inf
    pixel; what was not finite is left out, counted in the render's stats and said once."""
    scene = room()
    hot = scene.materials.add("Hot", emission=(np.finfo(np.float32).max,) * 3)
    scene.add_mesh(box((-0.3, 1.4, 2.0), (0.3, 1.9, 2.4)), hot, name="Hot")
    ctx = RenderContext.build(scene)
    result, _ = render(ctx, scene.camera, fast(), "rt")
    assert np.isfinite(result.combined).all()
    for img in result.passes.values():
        assert np.isfinite(img).all()
    dropped = result.stats["nonfinite_samples"]
    assert dropped > 0 and ctx.guard.dropped == dropped
    said = [m for m in ctx.render_messages() if "not finite" in m]
    assert len(said) == 1 and f"({dropped} samples)" in said[0]  # what F12 and the CLI report


def test_the_export_clamps_a_huge_light_and_says_so(addon, factory):
    """Finding 1: lights of 1e30 W and of 3e38 W at exposure 10 are exported within float32 (at
    ``LIGHT_POWER_MAX``) with one message each naming the light; a normal light is left as it is."""
    bpy = factory
    from ilv_engine.blender.export import export_scene

    for name, energy, exposure in (("Bright", 1e30, 0.0), ("Exposed", 3e38, 10.0), ("Normal", 100.0, 0.0)):
        light = bpy.data.lights.new(name, "POINT")
        light.energy = energy
        if hasattr(light, "exposure"):
            light.exposure = exposure
        bpy.context.scene.collection.objects.link(bpy.data.objects.new(name, light))
    model = export_scene(bpy.context.evaluated_depsgraph_get(), camera=False)
    power = dict(zip(model.lights.names, model.lights.power.max(axis=1)))
    assert power["Bright"] == np.float32(LIGHT_POWER_MAX) and power["Exposed"] == np.float32(LIGHT_POWER_MAX)
    assert power["Normal"] == pytest.approx(100.0)
    said = [m for m in model.messages if "beyond what float32" in m]
    assert len(said) == 2 and any("'Bright'" in m for m in said) and any("'Exposed'" in m for m in said)


# --------------------------------------------------------------------------- finding 2

@pytest.mark.parametrize("x", [0.0, 1e6, 1e7])
def test_a_far_cube_keeps_its_triangles(x):
    """Finding 2: a 1 m cube keeps its 12 triangles at x = 1e6 and 1e7 (it lost 10 and 12)."""
    cube = box((x, 0, 0), (x + 1, 1, 1)).astype(np.float32)
    tri, nrm, nonfinite, degenerate = clean_geometry(cube, np.zeros_like(cube))
    assert len(tri) == 12 and nonfinite == 0 and degenerate == 0
    # a 1 mm strip along x is kept there (its y coordinates are exact); a sliver thinner than the
    # rounding of its own coordinates across it, or of its edges' cross product, is dropped
    strip = np.array([[[x, 0, 0], [x + 1, 0, 0], [x + 0.5, 1e-3, 0]]], np.float32)
    assert clean_geometry(strip, np.zeros_like(strip))[3] == 0
    for y in (1e-9, 0.0):   # 1e-9 of a 1 m edge: the cross product's rounding
        sliver = np.array([[[x, 0, 0], [x + 1, 0, 0], [x + 0.5, y, 0]]], np.float32)
        assert clean_geometry(sliver, np.zeros_like(sliver))[3] == 1


@pytest.mark.parametrize("x", [1e6, 1e7])
@pytest.mark.parametrize("facing", ["floor", "wall"])
def test_ray_offsets_scale_with_the_coordinates_along_the_normal(x, facing):
    """Finding 2: off a floor at z = 0 far out in x, rays start a few float32 steps of the largest
    coordinate above it, and off a wall facing x at x 16-32 float32 steps of x away from it (not
    1e-5 x 1e6 = 10 m, which lifted them out of the room), and never hit their own triangle."""
    tri = np.array([[[x - 50, -50, 0], [x + 50, -50, 0], [x, 50, 0]]], np.float32)
    normal = np.float32([0, 0, 1])
    if facing == "wall":  # the same triangle in the plane x = const, facing +x
        tri = np.array([[[x, -50, -50], [x, 50, -50], [x, 0, 50]]], np.float32)
        normal = np.float32([1, 0, 0])
    axis = int(np.argmax(normal))
    rng = np.random.default_rng(5)
    n = 4000
    p = (rng.dirichlet([1, 1, 1], n) @ tri[0].astype(np.float64)).astype(np.float32)
    p[:, axis] = tri[0, 0, axis]
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = offset_origin(p, np.tile(normal, (n, 1)), d.astype(np.float32))
    moved = np.abs(o[:, axis].astype(np.float64) - p[:, axis])
    step = float(np.spacing(np.float32(x)))   # float32's step at x: 0.0625 at 1e6, 1 at 1e7
    # the floor: 2 steps of x (the hit distance's error); the wall: 16-32 steps of x across it, 2 of x
    assert np.all(moved > 0) and np.all(moved <= 1e-4 + (4 if facing == "floor" else 40) * step), moved.max()
    others = [k for k in range(3) if k != axis]
    assert np.all(o[:, others] == p[:, others])  # along the normal only
    assert not Tracer(tri, threads=1).intersect(o, d.astype(np.float32)).hit.any()


def test_a_room_at_1e6_renders_like_at_the_origin():
    """Finding 2: the room moved by 1e6 m in x renders (RT and ILV) with a mean within 5 % of the room
    at the origin (it rendered at a fifth of it: offsets of 10 m put rays outside the room)."""
    for method in ("rt", "ilv"):
        near = render_scene(room(), method).combined.mean()
        far = render_scene(room(shift=1e6), method).combined.mean()
        assert abs(far - near) <= 0.05 * near, (method, near, far)
