"""The ILV cache inside whole renders (``methods.render``): accuracy against RT, reuse, invalidation."""
import functools

import numpy as np
import pytest

from core_util import box, build
from ilv_engine import methods
from ilv_engine.ilv import ILVSettings
from ilv_engine.scene import POINT, Camera, SceneModel
from ilv_engine.settings import RenderSettings

GATHER = dict(gather_m=16, gather_n=32)


def room(wall=(0.7, 0.7, 0.7)):
    """A closed diffuse room with a red block and a small point light: most of the light is indirect."""
    sc = SceneModel()
    w = sc.materials.add("wall", base_color=wall, specular=0.0)
    r = sc.materials.add("red", base_color=(0.8, 0.2, 0.2), specular=0.0)
    sc.add_mesh(box((-1, -1, 0), (1, 1, 2)), w, name="Room")
    sc.add_mesh(box((-0.4, -0.2, 0), (0.1, 0.3, 0.7)), r, name="Block")
    sc.lights.add(POINT, position=(0.3, -0.2, 1.7), power=(60.0,) * 3, radius=0.05)
    return sc


def camera(dx=0.0):
    return Camera.look_at((dx, -0.95, 1.0), (dx, 1.0, 0.7), fov_deg=70, width=20, height=20)


def settings(seed=1):
    return RenderSettings(pixel_samples=4, light_samples=4, threads=1, seed=seed, tile_size=10, **GATHER)


@functools.cache
def rendered_cache():
    """An ILV cache filled by an F12 render of the room at 64 x 48 (records of many radii), for the
    tests that compare the cache's compiled searches with their oracles (``oracles/ilv.py``)."""
    cam = Camera.look_at((0.0, -0.95, 1.0), (0.0, 1.0, 0.7), fov_deg=70, width=64, height=48)
    st = RenderSettings(light_samples=1, threads=1, gather_m=8, gather_n=16)
    _, cache = methods.render(build(room()), cam, st, "ilv", ilv_settings=ILVSettings(gather_m=8, gather_n=16))
    return cache


@pytest.fixture(scope="module")
def ctx():
    return build(room())


@pytest.fixture(scope="module")
def first(ctx):
    return methods.render(ctx, camera(), settings(), "ilv", ilv_settings=ILVSettings(**GATHER))


def test_ilv_image_close_to_rt(ctx, first):
    """Same direct light, interpolated indirect light: means within 4 % of the RT's.

    RT: 20 x 20 pixels with 512 gather cells each, its image mean has well under 1 % noise; the ILV
    interpolation (irradiance with gradients, weights of section 4.2.1) measured 1.5 % off.
    """
    rt, none = methods.render(ctx, camera(), settings(), "rt")
    assert none is None
    ilv, cache = first
    img = ilv.combined
    assert img.shape == (20, 20, 3) and np.isfinite(img).all() and (img >= 0).all()
    ref = rt.combined
    ind_rt, ind_ilv = rt.passes["indirect"].mean(), ilv.passes["indirect"].mean()
    assert ind_rt > 0.5 * ref.mean(), "the scene should be lit mostly indirectly"
    np.testing.assert_allclose(img.mean(), ref.mean(), rtol=0.04)
    np.testing.assert_allclose(ind_ilv, ind_rt, rtol=0.05)
    # per pixel too: measured relMSE 0.0021 and largest error 0.158 (RT's own noise mostly, the
    # direct pass being identical); the gradient's sign flipped gives 0.0065 and 0.342
    from ilv_engine.metrics import relmse

    assert relmse(img, ref) < 0.0045
    assert np.abs(img - ref).max() < 0.32
    # the direct light does not go through the cache: identical seeds, identical direct pass
    np.testing.assert_allclose(ilv.passes["direct"], rt.passes["direct"], rtol=1e-5, atol=1e-7)
    # per-channel means too (colour bleeding from the red block)
    np.testing.assert_allclose(img.mean(axis=(0, 1)), ref.mean(axis=(0, 1)), rtol=0.05)
    st = ilv.stats
    assert st["records_created"] == st["records"] == len(cache) > 0
    assert st["records_created"] < 0.5 * 20 * 20, "records should be shared between pixels"
    assert st["records_reused"] == 20 * 20 * 4 and 0 < st["mean_weight"] <= 1
    assert st["bytes_per_record"] <= 200


def test_second_frame_reuses_the_cache(ctx, first):
    ilv1, cache = first
    n1 = ilv1.stats["records_created"]
    before = len(cache)
    ilv2, cache2 = methods.render(ctx, camera(dx=0.03), settings(seed=2), "ilv", cache=cache,
                                  ilv_settings=ILVSettings(**GATHER))
    assert cache2 is cache
    st = ilv2.stats
    assert st["records_created"] < 0.25 * n1, f"{st['records_created']} new records vs {n1} in the first frame"
    # every camera sample hits the closed room and is served by records (old or new)
    assert st["records_reused"] == 20 * 20 * 4
    assert len(cache) == before + st["records_created"] == st["records"]
    assert st["gather_rays"] < 0.25 * ilv1.stats["gather_rays"]
    img = ilv2.combined
    assert np.isfinite(img).all()
    np.testing.assert_allclose(img.mean(), ilv1.combined.mean(), rtol=0.05)


def test_same_scene_rebuilt_keeps_the_cache(first):
    _, cache = first
    ctx2 = build(room())  # a new context of an identical scene: same fingerprint
    res, cache2 = methods.render(ctx2, camera(dx=0.01), settings(seed=3), "ilv", cache=cache,
                                 ilv_settings=ILVSettings(**GATHER))
    assert cache2 is cache and cache.ctx is ctx2
    assert res.stats["records"] == len(cache)


def test_changed_scene_makes_a_new_cache(first):
    _, cache = first
    ctx2 = build(room(wall=(0.5, 0.6, 0.7)))
    res, cache2 = methods.render(ctx2, camera(), settings(), "ilv", cache=cache, ilv_settings=ILVSettings(**GATHER))
    assert cache2 is not cache
    assert cache2.key != cache.key
    assert res.stats["records"] == res.stats["records_created"] == len(cache2) > 0
    assert cache.ctx is not ctx2  # the old cache was left alone
    # a changed gather size is a different cache as well
    res3, cache3 = methods.render(ctx2, camera(), settings(), "ilv", cache=cache2,
                                  ilv_settings=ILVSettings(gather_m=8, gather_n=16))
    assert cache3 is not cache2 and res3.stats["records"] == res3.stats["records_created"]


@pytest.mark.parametrize("change", [
    dict(criteria=dict(irradiance_change=0.2)), dict(criteria=dict(s_curv=0.99)),
    dict(criteria=dict(min_records=3)), dict(min_radius_pixels=1.0), dict(max_radius_pixels=3.0),
    dict(seed_fraction=0.05)])
def test_a_changed_ilv_setting_gives_the_image_a_fresh_cache_gives(ctx, change):
    """A second F12 after an ILV setting changed (criteria, radii ...) must not reuse the first
    render's records: it gives exactly the image a fresh process gives with the new settings."""
    from ilv_engine.ilv import Criteria

    _, cache = methods.render(ctx, camera(), settings(), "ilv", ilv_settings=ILVSettings(**GATHER))
    kw = dict(change)
    if "criteria" in kw:
        kw["criteria"] = Criteria(**kw["criteria"])
    new = ILVSettings(**GATHER, **kw)
    again, cache2 = methods.render(ctx, camera(), settings(), "ilv", cache=cache, ilv_settings=new)
    fresh, _ = methods.render(ctx, camera(), settings(), "ilv", ilv_settings=new)
    assert cache2 is not cache
    np.testing.assert_array_equal(again.combined, fresh.combined)


def test_the_cache_computes_its_own_key(ctx):
    """The key is the cache's own (scene without camera + settings): the seed and the work's split
    leave it, any other setting changes it, and a rebind to an edited scene takes the new scene's."""
    from ilv_engine.ilv import ILVCache

    ilv = ILVSettings(**GATHER)
    cache = ILVCache(ctx, settings(), ilv)
    assert cache.key == ILVCache.key_for(ctx.scene, settings(), ilv)
    assert ILVCache.key_for(ctx.scene, settings(seed=9).with_(threads=2, max_rays_per_batch=1000), ilv) == cache.key
    assert ILVCache.key_for(ctx.scene, settings().with_(light_samples=8), ilv) != cache.key
    assert ILVCache.key_for(ctx.scene, settings(), ILVSettings(**GATHER, split_threshold=8)) != cache.key
    edited = build(room(wall=(0.5, 0.6, 0.7)))
    cache.rebind(edited, settings())
    assert cache.key == ILVCache.key_for(edited.scene, settings(), ilv) != ILVCache.key_for(ctx.scene, settings(), ilv)
    assert ILVCache.reuse_or_new(cache, edited, settings(), ilv) is cache
    assert ILVCache.reuse_or_new(cache, ctx, settings(), ilv) is not cache
