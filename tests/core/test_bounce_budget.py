"""Cycles' bounce limits over the whole path (issue 15: Sphere Flake 3's glass was 3-7 % brighter than
Cycles', its image 1.9 %): a point the camera reaches through mirrors or glass keeps for its own paths
and caustics only the bounces its camera chain left, as Cycles' ``path_state_next`` counts them (a
vertex past a limit gives emission only)."""
from __future__ import annotations

import numpy as np

from core_util import box, build, smooth_sphere
from ilv_engine.caustics import CausticCache
from ilv_engine.integrator import continue_paths
from ilv_engine.integrator.camera_paths import camera_chain, COMPONENTS
from ilv_engine.scene import POINT, SceneModel
from ilv_engine.settings import RenderSettings


def closed_room():
    """A closed grey room (seen from inside) with a point light: every path bounces until a limit."""
    sc = SceneModel()
    wall = sc.materials.add("wall", base_color=(0.7, 0.7, 0.7), specular=0.0)
    sc.add_mesh(box((-2, -2, 0), (2, 2, 3))[:, ::-1], wall, name="Room")
    sc.lights.add(POINT, position=(0.3, -0.2, 2.5), power=(80.0,) * 3, radius=0.0)
    return build(sc)


def glass_room():
    sc = SceneModel()
    wall = sc.materials.add("wall", base_color=(0.5, 0.5, 0.5), specular=0.0)
    sc.add_mesh(box((-3, -3, 0), (3, 3, 4))[:, ::-1], wall, name="Room")
    glass = sc.materials.add("glass", base_color=(1, 1, 1), transmission=1.0, ior=1.5, roughness=0.0)
    tris, nrm = smooth_sphere((0, 0, 1.5), 0.6, rings=24, segments=48)
    sc.add_mesh(tris, glass, normals=nrm, name="Ball")
    sc.lights.add(POINT, position=(0.4, -0.2, 3.5), power=(50.0,) * 3, radius=0.0)
    return build(sc)


def rays_down(n, rng):
    o = np.c_[rng.uniform(-1, 1, (n, 2)), np.full(n, 1.5)].astype(np.float32)
    d = np.tile(np.array([0, 0, -1], np.float32), (n, 1))
    return o, d


def test_a_path_left_one_bounce_by_its_camera_chain_gathers_one_bounce():
    """chain = (max - 1) bounces: the gather ray's vertex gets its next-event estimate and no more,
    as a path of one diffuse bounce would (the same random numbers); chain = max: nothing."""
    ctx = closed_room()
    st = RenderSettings(threads=1)
    o, d = rays_down(2000, np.random.default_rng(0))
    full, _ = continue_paths(ctx, st, o, d, np.random.default_rng(5), None)
    left_one = np.tile(np.array([[st.max_bounces - 1, 0, 0]], np.int32), (len(o), 1))
    one, _ = continue_paths(ctx, st, o, d, np.random.default_rng(5), None, chain=left_one)
    ref, _ = continue_paths(ctx, st.with_(diffuse_bounces=1), o, d, np.random.default_rng(5), None)
    np.testing.assert_array_equal(one, ref)
    assert full.mean() > 1.3 * one.mean() > 0  # the room's later bounces are gone
    none, _ = continue_paths(ctx, st, o, d, np.random.default_rng(5), None, chain=left_one + [[1, 0, 0]])
    assert not none.any()
    # a chain that used every refraction still lets a diffuse path go on: only its kind is spent
    refr = np.tile(np.array([[2, 0, st.transmission_bounces]], np.int32), (len(o), 1))
    kept, _ = continue_paths(ctx, st, o, d, np.random.default_rng(5), None, chain=refr)
    assert kept.mean() > 0.9 * full.mean()
    first = np.empty(len(o), np.float32)
    continue_paths(ctx, st, o, d, np.random.default_rng(5), None, first_hit=first, chain=left_one + [[1, 0, 0]])
    assert np.isinf(first).all()
    # Max Bounces 0 (Cycles: direct light only): a gather ray brings back nothing, chain or not
    zero, _ = continue_paths(ctx, st.with_(max_bounces=0), o, d, np.random.default_rng(5), None)
    assert not zero.any()


def test_the_camera_chain_tells_its_shading_points_the_bounces_it_took():
    """Camera rays through the glass ball reach the floor after two refractions (chain (2, 0, 2)),
    or after a reflection off it (1, 1, 0); points seen directly carry no chain (zeros)."""
    ctx = glass_room()
    st = RenderSettings(threads=1)
    n = 4000
    rng = np.random.default_rng(1)
    o = np.tile(np.array([[0.0, 0.0, 3.9]], np.float32), (n, 1))
    d = np.c_[rng.uniform(-0.3, 0.3, (n, 2)), -np.ones(n)].astype(np.float32)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    out = {c: np.zeros((n, 3)) for c in COMPONENTS}
    sp = camera_chain(ctx, st, o, d, np.arange(n), np.zeros(n, np.int64), np.ones(n, np.float32), out, rng, None)
    chain = sp.surface.chain
    assert chain is not None and chain.shape == (len(sp.pixel), 3)
    direct = sp.tag == 0
    assert direct.any() and not chain[direct].any()
    through = chain[sp.tag == 2]
    assert len(through) > 100
    assert (through[:, 0] == through[:, 1] + through[:, 2]).all()  # every bounce is a reflection or a refraction
    two = (through == [2, 0, 2]).all(axis=1)
    assert two.mean() > 0.5


def test_photons_know_their_delta_events_and_a_spent_budget_sees_none_of_them():
    """Photons through the ball: mostly two refractions, (2, 0, 1) with the one nearest the light left
    out of the kinds. A floor point whose camera chain spent every refraction but one still sees
    them; one that spent them all, or all bounces but one, does not; no budget: all of them."""
    ctx = glass_room()
    st = RenderSettings(threads=1)
    cache = CausticCache(ctx, st)
    cache.refine(100_000)
    ev = cache.photons.events
    assert ev.shape == (len(cache.photons), 3) and ev.dtype == np.int16
    assert ((ev == [2, 0, 1]).all(axis=1)).mean() > 0.5
    assert (ev[:, 0] >= 1).all() and (ev[:, 1] + ev[:, 2] == ev[:, 0] - 1).all()
    p = np.array([[0.0, 0.0, 0.0]] * 4, np.float32)
    nrm = np.tile(np.array([[0, 0, 1]], np.float32), (4, 1))
    free, _ = cache.estimate(p[:1], nrm[:1])
    chains = np.array([[0, 0, 0], [2, 0, st.transmission_bounces - 1], [2, 0, st.transmission_bounces],
                       [st.max_bounces - 1, 0, 0]], np.int32)
    e, _ = cache.estimate(p, nrm, cache.budget_of(chains))
    assert free[0, 0] > 0
    np.testing.assert_allclose(e[0], free[0], rtol=1e-6)
    np.testing.assert_allclose(e[1], free[0], rtol=1e-6)
    assert e[2, 0] < 0.05 * free[0, 0]  # only photons that reflected on their way are left
    assert e[3, 0] < 0.05 * free[0, 0]  # only one-event chains (glancing reflections) are left


def test_an_ilv_record_knows_the_share_of_its_light_each_bounce_count_brings_and_a_chain_keeps_that_share():
    """A record in the closed room: the share of its E within j bounces grows with j to the whole at
    12 (its paths keep within the limit), and one bounce brings less than the whole. A point at
    the record reached after max - 1 bounces gets E times that one-bounce share; one seen directly, E."""
    from dataclasses import replace

    from ilv_engine.ilv import ILVCache, ILVSettings
    from ilv_engine.integrator import Surface

    ctx = closed_room()
    st = RenderSettings(threads=1)
    for guard in (False, True):  # the share from pairs found for it, or from the leak guard's
        cache = ILVCache(ctx, st, ILVSettings(gather_m=16, gather_n=32, leak_guard=guard))
        p = np.array([[0.2, 0.1, 0.0]], np.float32)
        nrm = np.array([[0, 0, 1]], np.float32)
        s = Surface(p, nrm, nrm.copy(), nrm.copy(), nrm.copy(), np.zeros(1, np.int32), nrm.copy(),
                    np.zeros(1, np.int32))
        cache.create(s, np.random.default_rng(2))
        share = cache.records.budget[0].astype(int)
        assert share[-1] == 255 and (np.diff(share) >= 0).all() and share[0] < 0.9 * 255
        seen = cache.lookup(s).irradiance[0]
        late = cache.lookup(replace(s, chain=np.array([[st.max_bounces - 1, 0, 0]], np.int32))).irradiance[0]
        np.testing.assert_allclose(late, seen * share[0] / 255.0, rtol=1e-5)
        spent = cache.lookup(replace(s, chain=np.array([[st.max_bounces, 0, 0]], np.int32))).irradiance[0]
        assert not spent.any()
        early = cache.lookup(replace(s, chain=np.array([[1, 0, 1]], np.int32))).irradiance[0]
        np.testing.assert_allclose(early, seen * share[st.max_bounces - 2] / 255.0, rtol=1e-5)


def test_diffuse_bounces_0_shows_no_caustic_on_the_next_render_without_new_photons():
    """Cycles with Diffuse Bounces 0 shows no caustic on a diffuse floor (its first bounce is past the
    limit). The setting takes effect on the next render, with the photons already shot (the caustic
    cache is kept: its key is the photon count and the other limits)."""
    from ilv_engine.integrator import shade_pixels
    from ilv_engine.scene import Camera

    ctx = glass_room()
    cam = Camera.look_at((0.0, -2.5, 3.0), (0.0, 0.0, 0.0), width=16, height=16)
    yy, xx = np.mgrid[0:16, 0:16]
    st = RenderSettings(threads=1, pixel_samples=1, gather_m=2, gather_n=4)
    on = shade_pixels(ctx, st, cam, xx.ravel(), yy.ravel(), np.random.default_rng(0))["caustics"]
    cache = ctx.caustics_for(st)
    off = shade_pixels(ctx, st.with_(diffuse_bounces=0), cam, xx.ravel(), yy.ravel(), np.random.default_rng(0))
    assert on.sum() > 0 and not off["caustics"].any()
    assert ctx.caustics_for(st.with_(diffuse_bounces=0)) is cache
