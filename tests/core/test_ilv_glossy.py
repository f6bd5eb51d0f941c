"""View-dependent indirect light on glossy surfaces (the icosahedron's job, paper section 3).

A rough metal floor reflects a brightly lit red wall. Its indirect (glossy) radiance
changes with the view direction; the ILV cache must follow it: the glossy records
are found by the view direction's icosahedron face and their light vectors (D, M)
re-evaluated for the new direction.
"""
import numpy as np
import pytest

from core_util import build, quad
from ilv_engine import methods
from ilv_engine.ilv import ILVSettings
from ilv_engine.scene import AREA, Camera, SceneModel
from ilv_engine.settings import RenderSettings


def scene():
    sc = SceneModel()
    metal = sc.materials.add("metal", base_color=(0.9, 0.9, 0.9), metallic=1.0, roughness=0.35)
    red = sc.materials.add("red", base_color=(0.8, 0.1, 0.1), specular=0.0)
    sc.add_mesh(quad((0, 0, 0), (2, 0, 0), (0, 2, 0)), metal, name="Floor")
    sc.add_mesh(quad((0, 2, 1), (2, 0, 0), (0, 0, 1)), red, name="Wall")
    # a light that shines on the wall only (one-sided, facing +Y away from the floor's view)
    sc.lights.add(AREA, position=(0, 0.8, 1.0), direction=(0, 1, 0), axis_u=(1, 0, 0), axis_v=(0, 0, 1),
                  power=(200.0,) * 3, size_u=1.0, size_v=1.0)
    return sc


def cam(eye):
    return Camera.look_at(eye, (0, 0.3, 0), fov_deg=30, width=8, height=8)


@pytest.fixture(scope="module")
def ctx():
    return build(scene())


def render(ctx, eye, method, cache=None, seed=0):
    st = RenderSettings(pixel_samples=4, light_samples=2, gather_m=24, gather_n=48, threads=1, seed=seed,
                        tile_size=8)
    ilv = ILVSettings(gather_m=24, gather_n=48)
    return methods.render(ctx, cam(eye), st, method, cache=cache, ilv_settings=ilv)


def test_glossy_indirect_follows_the_view_direction(ctx):
    low, high = (0, -2.0, 0.4), (0, -0.6, 2.4)  # grazing view sees the wall mirrored; steep view less
    rt_low = render(ctx, low, "rt")[0].passes["indirect"].mean()
    rt_high = render(ctx, high, "rt")[0].passes["indirect"].mean()
    assert rt_low > 1.5 * rt_high > 0, "the scene must make the floor's indirect light view-dependent"
    res_low, cache = render(ctx, low, "ilv")
    res_high, cache = render(ctx, high, "ilv", cache=cache)
    assert cache.ico.face_count >= 20 and len(cache.store.glossy.pair_rec) > 0, "glossy records are filed by direction"
    ilv_low = res_low.passes["indirect"].mean()
    ilv_high = res_high.passes["indirect"].mean()
    assert ilv_low == pytest.approx(rt_low, rel=0.15)
    assert ilv_high == pytest.approx(rt_high, rel=0.15)
    # the second view made new records for its own directions (S_dir), not only reused the first's
    assert res_high.stats["records_created"] > 0


def test_glossy_records_are_not_reused_for_a_distant_direction(ctx):
    res, cache = render(ctx, (0, -2.0, 0.4), "ilv")
    from ilv_engine.integrator import Surface

    rec = cache.records
    glossy = np.nonzero(cache.ctx.materials.spec_on[rec.material])[0]
    assert len(glossy)
    i = glossy[0]
    p = rec.position[i:i + 1]
    n = rec.normal[i:i + 1]
    far_dir = np.array([[0.0, 0.0, 1.0]], np.float32)  # straight down view: far from the grazing sigma
    assert float(far_dir[0] @ rec.sigma[i]) < cache.settings.criteria.s_dir
    s = Surface(p, n, n, n, n, rec.material[i:i + 1], far_dir, np.zeros(1, np.int32))
    look = cache.lookup(s)
    assert look.count[0] == 0                 # a pure metal needs no irradiance: only the 5D lookup runs
    near = cache.lookup(Surface(p, n, n, n, n, rec.material[i:i + 1], rec.sigma[i:i + 1], np.zeros(1, np.int32)))
    assert near.glossy_count[0] >= 1          # its own direction finds it
    sel = rec.sigma[glossy] @ far_dir[0] > cache.settings.criteria.s_dir
    if not sel.any():
        assert look.glossy_count[0] == 0      # no glossy record was computed for that direction


def test_the_query_benchmark_runs_both_kinds():
    from benchmarks.bench_query import run

    rows = run(records=(300,), directions=(1, 8), queries=500)
    kinds = [(r["kind"], r["directions"]) for r in rows]
    assert kinds == [("glossy", 1), ("glossy", 8), ("diffuse", 1)]
    glossy1, _, diffuse = rows
    assert glossy1["mean_valid_glossy"] > 1 and glossy1["mean_valid_diffuse"] == 0
    assert diffuse["mean_valid_diffuse"] > 1 and diffuse["mean_valid_glossy"] == 0
    assert all(r["us_per_query"] > 0 for r in rows)
