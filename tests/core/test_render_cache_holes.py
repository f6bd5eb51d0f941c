"""Issue 14, part B: the G-buffer (``gbuffer.primary_gbuffer``, ``keep_visible``), the edge-aware hole
fill (``gbuffer.hole_surfaces`` + ``fill_holes(frame, surface, points)``) and the subpixel pixel filter
(``pixel_filter(..., offset)``), each against its numpy oracle (tests/core/oracles/render_cache.py) or
the plain ray tracing, and against what it is for: never crossing surfaces."""
import copy
import dataclasses
import types

import numpy as np
import pytest

from ilv_engine.camera import project
from ilv_engine.flicker import first_hits
from ilv_engine.render_cache.gbuffer import HoleSurface, hole_surfaces, keep_visible, primary_gbuffer
from ilv_engine.render_cache.holes import fill_holes
from ilv_engine.render_cache.points import PointCache
from ilv_engine.render_cache.reconstruction import pixel_filter
from ilv_engine.render_cache.reproject import Frame
from ilv_engine.sampling import filter_weight
from ilv_engine.scene import Camera
from ilv_engine.tracer import Tracer
from oracles import render_cache as oracle
from test_session import room

N = 48


@pytest.fixture(scope="module")
def view():
    """The room seen through every pixel: its first hits as points (colour per object and facing),
    and a tracer for ``hole_surfaces``."""
    sc = room()
    tr = Tracer(sc.triangles, threads=1)
    cam = Camera.look_at((0.0, -0.95, 1.0), (0.0, 1.0, 0.7), fov_deg=70, width=N, height=N)
    h = first_hits(tr, cam)
    obj = np.where(h.hit, sc.object_index[np.maximum(h.prim, 0)], -1).astype(np.int32)
    depth = np.full((N, N), 1e4, np.float32)
    depth[h.hit] = project(cam, h.position[h.hit])[2]
    base = np.array([[0.7, 0.7, 0.7], [0.8, 0.2, 0.2]], np.float32)
    color = (base[np.maximum(obj, 0)] * (0.3 + np.abs(h.normal @ np.float32([0.3, 0.5, 0.8]))[..., None]))
    color = np.where(obj[..., None] >= 0, color, np.float32(0.05)).astype(np.float32)
    t = sc.triangles.astype(np.float64)
    ng = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    ng = (ng / np.linalg.norm(ng, axis=1, keepdims=True)).astype(np.float32)
    return types.SimpleNamespace(scene=sc, ctx=types.SimpleNamespace(tracer=tr, tri_ng=ng), camera=cam, hits=h,
                                 obj=obj, depth=depth, color=color)


def frame_of(v, has):
    """The frame whose points are ``v``'s first hits at the pixels ``has`` (slots in a shuffled order)."""
    pc = PointCache(2 * N * N)
    order = np.random.default_rng(3).permutation(N * N)
    slots = np.empty(N * N, np.int64)
    slots[order] = pc.add(v.hits.position.reshape(-1, 3)[order], v.color.reshape(-1, 3)[order],
                          obj=v.obj.ravel()[order], normal=v.hits.normal.reshape(-1, 3)[order])
    f = Frame(np.where(has[..., None], v.color, 0).astype(np.float32), np.where(has, v.depth, np.inf).astype(np.float32),
              np.where(has, slots.reshape(N, N), -1), np.zeros((N, N), np.uint8), np.zeros((N, N), np.float32),
              has.astype(np.int32))
    return f, pc


def disoccluded(rng, share=0.1, box=(12, 34, 8, 30)):
    has = rng.random((N, N)) >= share
    y0, y1, x0, x1 = box
    has[y0:y1, x0:x1] = False
    return has


def test_hole_surfaces_are_the_first_hits(view):
    mask = disoccluded(np.random.default_rng(0))
    mask = ~mask
    s = hole_surfaces(view.ctx, view.camera, mask, view.scene.object_index)
    h = view.hits
    np.testing.assert_array_equal(s.mask, mask)
    hit = mask & h.hit
    np.testing.assert_allclose(s.depth[hit], view.depth[hit], rtol=1e-5)
    assert np.isinf(s.depth[~hit]).all()
    np.testing.assert_array_equal(s.normal[hit], h.normal[hit])
    np.testing.assert_array_equal(s.object[hit], view.obj[hit])
    assert (s.object[~hit] == -1).all() and (s.normal[~mask] == 0).all()
    assert set(np.unique(s.object[hit])) == {0, 1}  # the room and the block
    # a mask of the wrong shape traces nothing, without an error
    bad = hole_surfaces(view.ctx, view.camera, np.ones((3, 3), bool), view.scene.object_index)
    assert not bad.mask.any() and bad.depth.shape == (N, N)


@pytest.mark.parametrize("threads", [1, 3])
@pytest.mark.parametrize("ortho", [False, True])
def test_the_primary_gbuffer_is_every_pixels_first_hit(view, threads, ortho):
    cam = view.camera
    if ortho:
        cam = Camera.look_at((0.0, -0.95, 1.0), (0.0, 1.0, 0.7), width=N, height=N - 7, ortho_scale=1.6)
    full = np.ones((cam.height, cam.width), bool)
    a = hole_surfaces(view.ctx, cam, full, view.scene.object_index)
    b = primary_gbuffer(view.ctx, cam, view.scene.object_index, threads)
    assert b.mask.all() and b.depth.shape == (cam.height, cam.width)
    np.testing.assert_array_equal(b.object, a.object)
    hit = np.isfinite(a.depth)
    assert hit.mean() > 0.5 and set(np.unique(b.object[hit])) == {0, 1}
    np.testing.assert_array_equal(np.isfinite(b.depth), hit)
    np.testing.assert_allclose(b.depth[hit], a.depth[hit], rtol=1e-5)
    np.testing.assert_allclose(b.position[hit], a.position[hit], atol=1e-5)
    np.testing.assert_allclose(b.normal[hit], a.normal[hit], atol=1e-5)
    assert (b.normal[~hit] == 0).all() and (b.object[~hit] == -1).all()
    # an object index that does not match the triangles: every hit of object -1
    c = primary_gbuffer(view.ctx, cam, np.zeros(3, np.int32), threads)
    assert (c.object == -1).all() and np.array_equal(np.isfinite(c.depth), hit)


def test_keep_visible_empties_the_pixels_whose_point_lies_elsewhere(view):
    """A point is shown only on the surface its pixel's ray met: a point of another object, of the
    background, or of the same wall but another place along the ray (off its plane) leaves a hole;
    each pixel's own first hit, and a neighbour's hit on the same flat wall, stay."""
    f, pc = frame_of(view, np.ones((N, N), bool))
    gb = primary_gbuffer(view.ctx, view.camera, view.scene.object_index)
    g = copy.deepcopy(f)
    assert keep_visible(g, gb, pc) == 0 and np.array_equal(g.point, f.point)
    obj, hit = view.obj, view.hits.hit
    ys, xs = np.nonzero(hit & (obj == 0))
    room_px = list(zip(ys.tolist(), xs.tolist()))
    block = f.point[obj == 1][0]
    background = f.point[~hit][0] if (~hit).any() else None
    far = f.point[N - 1, N // 2]  # the floor near the camera: off the plane of the far wall's pixels
    y, x = room_px[len(room_px) // 2]
    cases = {(y, x): block}
    wall = [(yy, xx) for yy, xx in room_px if abs(view.hits.normal[yy, xx, 1]) > 0.99]  # the back wall
    (wy, wx) = wall[len(wall) // 3]
    cases[(wy, wx)] = far
    neighbour = (wy, wx + 1) if (wy, wx + 1) in set(wall) else (wy, wx - 1)
    cases[neighbour] = f.point[wy, wx]  # the same wall, one pixel over: kept
    if background is not None:
        cases[room_px[-1]] = background
    g = copy.deepcopy(f)
    for (yy, xx), slot in cases.items():
        g.point[yy, xx] = slot
    emptied = keep_visible(g, gb, pc)
    assert emptied == len(cases) - 1
    for (yy, xx), slot in cases.items():
        if (yy, xx) == neighbour:
            assert g.point[yy, xx] == slot
        else:
            assert g.point[yy, xx] == -1 and np.isinf(g.depth[yy, xx]) and g.variance[yy, xx] == -1
    untouched = np.ones((N, N), bool)
    for k in cases:
        untouched[k] = False
    np.testing.assert_array_equal(g.point[untouched], f.point[untouched])
    # a G-buffer of another size changes nothing
    h = copy.deepcopy(f)
    h.point[y, x] = block
    assert keep_visible(h, HoleSurface.empty((3, 3)), pc) == 0 and h.point[y, x] == block


@pytest.mark.parametrize("share", [0.05, 0.3, 0.9])
def test_surface_fill_matches_its_oracle(view, share):
    rng = np.random.default_rng(int(share * 100))
    has = disoccluded(rng, share)
    f, pc = frame_of(view, has)
    s = hole_surfaces(view.ctx, view.camera, f.empty, view.scene.object_index)
    s.mask[0, :7] = False  # a few holes of unknown surface: filled as the plain fill would
    a = oracle.fill_holes(copy.deepcopy(f), s, pc)
    b = fill_holes(copy.deepcopy(f), s, pc)
    np.testing.assert_array_equal(a.unfilled, b.unfilled)
    np.testing.assert_allclose(a.color, b.color, rtol=1e-6, atol=1e-7)
    assert np.isfinite(b.color).all() and (b.color.max(-1) > 0).all()
    np.testing.assert_array_equal(b.color[has], f.color[has])  # the points keep their colours
    assert b.unfilled.any() and not b.unfilled[has].any()


def test_holes_take_colour_only_from_their_surface(view):
    """Every hole on the block, the room or the background shows that surface's colour (the points'
    colour is constant per surface facet here), where the blind fill mixes them at the block's edges."""
    has = disoccluded(np.random.default_rng(1), 0.2)
    f, pc = frame_of(view, has)
    s = hole_surfaces(view.ctx, view.camera, f.empty, view.scene.object_index)
    got = fill_holes(copy.deepcopy(f), s, pc)
    blind = fill_holes(copy.deepcopy(f))
    hole = ~has
    err = np.abs(got.color - view.color).max(-1)[hole]
    err_blind = np.abs(blind.color - view.color).max(-1)[hole]
    assert np.median(err) < 1e-6  # a hole's neighbours on its surface facet have its colour
    assert (err < 1e-6).mean() > 0.97
    assert (err_blind > 1e-3).mean() > 3 * max((err > 1e-3).mean(), 0.01)
    assert not np.array_equal(blind.unfilled, got.unfilled) and not blind.unfilled.any()
    # background (the closed room shows none: its top rows made background here) only from background
    f.color[:6] = 0.05
    pc.normal[f.point[:6][has[:6]]] = 0.0
    s.depth[:6], s.normal[:6], s.object[:6] = np.inf, 0.0, -1
    got = fill_holes(copy.deepcopy(f), s, pc)
    bg = hole.copy()
    bg[6:] = False
    assert bg.sum() > 10
    np.testing.assert_allclose(got.color[bg], 0.05, rtol=1e-6)
    below = hole[6:9] & ~got.unfilled[6:9]
    assert below.any() and (got.color[6:9][below] > 0.1).all()  # the surface below takes none of it


def test_unfilled_marks_what_no_nearby_compatible_point_reaches(view):
    rng = np.random.default_rng(2)
    has = disoccluded(rng, 0.0)
    block = view.obj == 1
    has &= ~block  # the block has no point at all: its holes take the blind fill and are unfilled
    f, pc = frame_of(view, has)
    s = hole_surfaces(view.ctx, view.camera, f.empty, view.scene.object_index)
    got = fill_holes(copy.deepcopy(f), s, pc)
    assert got.unfilled[block].all()
    assert np.isfinite(got.color[block]).all() and (got.color[block].max(-1) > 0).all()
    # the middle of the disoccluded box, more than 3 pixels from every point: unfilled, but coloured
    # from its own surface (the compatible fill at any distance)
    inner = np.zeros((N, N), bool)
    inner[16:30, 12:26] = True
    inner &= ~block & view.hits.hit
    assert inner.any() and got.unfilled[inner].all()
    assert np.abs(got.color - view.color).max(-1)[inner].max() < 0.15
    # next to points of its surface: filled, not unfilled
    rim = np.zeros((N, N), bool)
    rim[12, 8:30] = True
    rim &= ~block
    assert not got.unfilled[rim & (view.obj == 0)].any()


def test_surface_fill_edge_cases(view):
    has = disoccluded(np.random.default_rng(4), 0.1)
    f, pc = frame_of(view, has)
    s = hole_surfaces(view.ctx, view.camera, f.empty, view.scene.object_index)
    blind = fill_holes(copy.deepcopy(f)).color
    # without the point cache, or with a surface of another shape: the blind fill, nothing raised
    np.testing.assert_array_equal(fill_holes(copy.deepcopy(f), s).color, blind)
    np.testing.assert_array_equal(fill_holes(copy.deepcopy(f), HoleSurface.empty((5, 5)), pc).color, blind)
    # nothing traced: every hole of unknown surface, the plain 3x3 / 7x7 rule
    got = fill_holes(copy.deepcopy(f), HoleSurface.empty((N, N)), pc)
    near = ~got.unfilled & ~has
    np.testing.assert_allclose(got.color[near], blind[near], rtol=1e-6)
    # no holes; all holes
    full = fill_holes(frame_of(view, np.ones((N, N), bool))[0], s, pc)
    assert not full.unfilled.any()
    none = fill_holes(frame_of(view, np.zeros((N, N), bool))[0], s, pc)
    assert none.unfilled.all()


# -- the subpixel pixel filter -----------------------------------------------------------------------
@pytest.mark.parametrize("width, kind", [(1.5, "BLACKMAN_HARRIS"), (2.5, "GAUSSIAN"), (3.0, "BOX"), (2.0, "BOX")])
@pytest.mark.parametrize("shape", [(1, 1), (2, 7), (37, 53)])
def test_offset_filter_matches_its_oracle(width, kind, shape, rng):
    img = (rng.random(shape + (3,)) ** 4 * 50).astype(np.float32)
    off = rng.random(shape + (2,)).astype(np.float32)
    got = pixel_filter(img, width, kind, off)
    np.testing.assert_allclose(got, oracle.pixel_filter(img, width, kind, off), rtol=2e-6, atol=1e-6)


def test_offset_filter_weights_samples_by_their_true_distance():
    img = np.zeros((9, 9, 3), np.float32)
    img[4, 4] = 1.0
    off = np.full((9, 9, 2), 0.5, np.float32)  # every sample at its pixel centre
    out = pixel_filter(img, 1.5, "BLACKMAN_HARRIS", off)[..., 0]
    f0, f1 = filter_weight([0.0, 1.0])
    # the neighbour's output: the impulse's weight f(1) f(0) over the sum of its 3x3's weights
    norm = (f0 + 2 * f1) ** 2
    assert out[4, 5] == pytest.approx(f1 * f0 / norm, rel=1e-5)
    assert out[4, 4] == pytest.approx(f0 * f0 / norm, rel=1e-5)
    # the impulse sampled near its pixel's right edge counts more to the right than to the left
    off[4, 4] = (0.95, 0.5)
    out = pixel_filter(img, 1.5, "BLACKMAN_HARRIS", off)[..., 0]
    assert out[4, 5] > 3 * out[4, 3] > 0
    # a flat image stays flat (normalised by the weights' sum), borders included
    flat = np.full((6, 5, 3), 0.25, np.float32)
    rnd = np.random.default_rng(0).random((6, 5, 2)).astype(np.float32)
    np.testing.assert_allclose(pixel_filter(flat, 1.5, "BLACKMAN_HARRIS", rnd), 0.25, rtol=1e-6)
    # a one-pixel box leaves the image alone; an offset of the wrong shape is ignored
    assert pixel_filter(img, 1.0, "BOX", off) is img
    np.testing.assert_array_equal(pixel_filter(img, 1.5, "BLACKMAN_HARRIS", rnd), pixel_filter(img))
    bad = off.copy()
    bad[0, 0] = (np.nan, 7.0)  # clamped / read as 0, never a crash
    assert np.isfinite(pixel_filter(img, 1.5, "BLACKMAN_HARRIS", bad)).all()


# -- the surface filter (reconstruction.surface_filter) --------------------------------------------
def noisy_view(view, rng, count_max=20):
    """The view's colours times noise (exponential: heavy-tailed, as few-sample radiance is), the
    background at 0.05, with random sample counts (0: a hole)."""
    noise = rng.exponential(1.0, (N, N, 1)).astype(np.float32)
    img = (view.color * noise).astype(np.float32)
    return img, rng.integers(0, count_max, (N, N)).astype(np.int32)


@pytest.mark.parametrize("threads", [1, 3])
def test_surface_filter_matches_its_oracle(view, threads):
    from ilv_engine.render_cache.reconstruction import surface_filter

    rng = np.random.default_rng(11)
    img, count = noisy_view(view, rng)
    gb = primary_gbuffer(view.ctx, view.camera, view.scene.object_index)
    keep = rng.random((N, N)) < 0.05
    got = surface_filter(img, count, gb, keep, threads)
    want = oracle.surface_filter(img, count, gb, keep)
    np.testing.assert_allclose(got, want, rtol=2e-5, atol=1e-6)
    stay = (count >= 16) | keep | ~np.isfinite(gb.depth)
    np.testing.assert_array_equal(got[stay], img[stay])  # well-sampled, kept and background pixels
    assert (got[~stay] != img[~stay]).mean() > 0.7  # (the rest: a few samples short of 16, or alone on their surface)


def test_surface_filter_spreads_noise_only_over_its_own_surface(view):
    """One sample a pixel: the noise on each surface falls by more than 4x in variance, and no
    pixel takes colour from another object or facet (each facet's noiseless colour is constant, so
    a filtered pixel's chromaticity stays its facet's)."""
    from ilv_engine.render_cache.reconstruction import surface_filter

    rng = np.random.default_rng(5)
    img, _ = noisy_view(view, rng)
    count = np.ones((N, N), np.int32)
    gb = primary_gbuffer(view.ctx, view.camera, view.scene.object_index)
    out = surface_filter(img, count, gb)
    surf = np.isfinite(gb.depth)
    rel_in = img[surf] / view.color[surf] - 1
    rel_out = out[surf] / view.color[surf] - 1
    assert rel_out.var() < 0.25 * rel_in.var()
    chroma = lambda c: c / c.sum(-1, keepdims=True)  # noqa: E731
    np.testing.assert_allclose(chroma(out[surf]), chroma(view.color[surf]), atol=1e-5)
    # facets: the block's faces differ in shading (their normals); the filter keeps them apart
    lum_true = view.color[surf].sum(-1)
    ratio = out[surf].sum(-1) / lum_true
    assert np.percentile(ratio, 1) > 0.3 and np.percentile(ratio, 99) < 3.0
    # without the surface test (every pixel one surface) the block's colour bleeds into the room
    blind = type(gb)(gb.mask, np.where(surf, 1.0, np.inf).astype(np.float32),
                     np.where(surf[..., None], np.float32([0, 0, 1]), 0).astype(np.float32),
                     np.where(surf, 0, -1).astype(np.int32), np.zeros_like(gb.position))
    mixed = surface_filter(img, count, blind)
    assert np.abs(chroma(mixed[surf]) - chroma(view.color[surf])).max() > 0.05


def test_surface_filter_edge_cases(view):
    from ilv_engine.render_cache.reconstruction import surface_filter

    img = np.ones((N, N, 3), np.float32)
    gb = primary_gbuffer(view.ctx, view.camera, view.scene.object_index)
    assert surface_filter(img, np.ones((3, 3), np.int32), gb) is img  # shapes that do not match
    assert surface_filter(img, np.ones((N, N), np.int32), HoleSurface.empty((4, 4))) is img
    np.testing.assert_array_equal(surface_filter(img, np.zeros((N, N), np.int32), gb), img)  # constant stays
    tiny = Camera.look_at((0.0, -0.95, 1.0), (0.0, 1.0, 0.7), fov_deg=70, width=1, height=1)
    one = surface_filter(np.full((1, 1, 3), 2.0, np.float32), np.ones((1, 1), np.int32),
                         primary_gbuffer(view.ctx, tiny, view.scene.object_index))
    np.testing.assert_array_equal(one, np.full((1, 1, 3), 2.0, np.float32))


def test_a_sparse_frame_spreads_its_samples_as_far_as_they_lie_apart(view):
    """``sparse_reach``: the progressive first picture's points are 8 % of the pixels, 3.5 px apart; the
    default reach (2 px at one sample) leaves most holes to one neighbour's noise, the sparse reach
    averages several."""
    from ilv_engine.render_cache.reconstruction import RADIUS, SIGMA, sparse_reach, surface_filter

    assert sparse_reach(1.0) == (RADIUS, SIGMA) and sparse_reach(0.9) == (RADIUS, SIGMA)
    r, s = sparse_reach(0.08)
    assert s == pytest.approx(1 / np.sqrt(0.08)) and r == 6
    assert sparse_reach(0.0) == (12, 8.0) and sparse_reach(float("nan")) == (RADIUS, SIGMA)
    rng = np.random.default_rng(8)
    img, _ = noisy_view(view, rng)
    count = (rng.random((N, N)) < 0.08).astype(np.int32)  # the sampled pixels; the rest holes (weight 0.25)
    gb = primary_gbuffer(view.ctx, view.camera, view.scene.object_index)
    surf = np.isfinite(gb.depth)

    def error(out):
        return float(np.mean((out[surf] / view.color[surf] - 1) ** 2))

    near = error(surface_filter(img, count, gb))
    r, s = sparse_reach((count > 0).mean())
    far = error(surface_filter(img, count, gb, radius=r, sigma=s))
    assert far < 0.6 * near, (far, near)


# -- the sparse frame's fill (reconstruction.surface_fill) -----------------------------------------
@pytest.mark.parametrize("threads", [1, 3])
def test_the_sparse_frames_surface_fill_matches_its_oracle(view, threads):
    """A sparse frame: 8 % of the pixels sampled (background ones too), the rest holes of no colour."""
    from ilv_engine.render_cache.reconstruction import sparse_reach, surface_fill

    rng = np.random.default_rng(12)
    img, count = noisy_view(view, rng)
    count = np.where(rng.random((N, N)) < 0.08, count + 1, 0).astype(np.int32)
    img[count == 0] = np.float32(7.0)  # (a hole's colour is none: it must not count)
    gb = primary_gbuffer(view.ctx, view.camera, view.scene.object_index)
    keep = (rng.random((N, N)) < 0.05) & (count > 0)
    r, s = sparse_reach((count > 0).mean())
    got, unreached = surface_fill(img, count, gb, keep, threads, radius=r, sigma=s)
    want, want_unreached = oracle.surface_filter(img, count, gb, keep, radius=r, sigma=s, fill=True)
    np.testing.assert_allclose(got, want, rtol=2e-5, atol=1e-6)
    np.testing.assert_array_equal(unreached, want_unreached)
    holes = count == 0
    reached = holes & ~unreached
    assert reached.mean() > 0.5 * holes.mean()  # (most holes lie within reach of a sample)
    assert (got[reached] != 7.0).all() and (got[unreached] == 7.0).all()
    np.testing.assert_array_equal(got[keep], img[keep])


@pytest.mark.parametrize("threads", [1, 2])
def test_surface_fill_fills_background_holes_from_the_background(threads):
    """A wall (right) beside the background (left), one sample in 9 on each: the background's holes
    take the background samples' mean, the wall's the wall's; against the oracle."""
    from ilv_engine.render_cache.reconstruction import surface_fill

    H = W = 24
    rng = np.random.default_rng(4)
    wall = np.zeros((H, W), bool)
    wall[:, W // 2:] = True
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float32)
    gb = HoleSurface(np.ones((H, W), bool), np.where(wall, 2.0, np.inf).astype(np.float32),
                     np.where(wall[..., None], np.float32([0, 0, 1]), 0).astype(np.float32),
                     np.where(wall, 3, -1).astype(np.int32),
                     np.where(wall[..., None], np.stack([xs * 0.01, ys * 0.01, np.full_like(xs, -2.0)], -1), 0)
                     .astype(np.float32))
    count = ((ys % 3 == 1) & (xs % 3 == 1)).astype(np.int32)
    img = np.where(wall[..., None], np.float32([1.0, 0.5, 0.25]), np.float32([0.1, 0.2, 0.4])).astype(np.float32)
    img = (img * rng.uniform(0.5, 1.5, (H, W, 1))).astype(np.float32)
    img[count == 0] = 9.0
    got, unreached = surface_fill(img, count, gb, None, threads, radius=4, sigma=3.0)
    want, want_unreached = oracle.surface_filter(img, count, gb, radius=4, sigma=3.0, fill=True)
    np.testing.assert_allclose(got, want, rtol=2e-5, atol=1e-6)
    np.testing.assert_array_equal(unreached, want_unreached)
    assert not unreached.any()
    chroma = got / got.sum(-1, keepdims=True)
    np.testing.assert_allclose(chroma[~wall], np.broadcast_to(np.float32([1, 2, 4]) / 7, chroma[~wall].shape),
                               atol=1e-5)
    np.testing.assert_allclose(chroma[wall], np.broadcast_to(np.float32([4, 2, 1]) / 7, chroma[wall].shape),
                               atol=1e-5)
    np.testing.assert_array_equal(got[~wall & (count > 0)], img[~wall & (count > 0)])  # (background samples kept)


def test_surface_fill_never_reaches_across_surfaces(view):
    """One sample on the block alone: the holes of the block take its colour, the room's holes around
    it stay unreached (the hole fill's to fill), whatever the reach."""
    from ilv_engine.render_cache.reconstruction import surface_fill

    gb = primary_gbuffer(view.ctx, view.camera, view.scene.object_index)
    block = view.obj == 1
    ys, xs = np.nonzero(block)
    k = len(ys) // 2
    count = np.zeros((N, N), np.int32)
    count[ys[k], xs[k]] = 1
    img = np.zeros((N, N, 3), np.float32)
    img[ys[k], xs[k]] = (3.0, 2.0, 1.0)
    out, unreached = surface_fill(img, count, gb, None, 1, radius=8, sigma=5.0)
    got = ~unreached & (count == 0)
    assert got.sum() > 10 and block[got].all()
    np.testing.assert_allclose(out[got], np.broadcast_to((3.0, 2.0, 1.0), out[got].shape), rtol=1e-6)
    assert unreached[~block].all()
    # a kept sample (a mirror's, glass') is shown as it is and fills the holes of its surface the same way
    keep = count > 0
    kept, kept_unreached = surface_fill(img, count, gb, keep, 2, radius=8, sigma=5.0)
    np.testing.assert_array_equal(kept, out)
    np.testing.assert_array_equal(kept_unreached, unreached)
    # shapes that do not match: nothing filled, every hole unreached
    same, left = surface_fill(img, np.zeros((3, 3), np.int32), gb)
    assert same is img and left.shape == (3, 3)


def test_the_hole_fill_takes_colours_already_filled_as_sources(view):
    """``fill_holes(..., known=)``: pixels without a point that hold a colour (the surface fill's) fill
    the holes beside them on their surface and keep their own colour."""
    has = np.zeros((N, N), bool)
    f, pc = frame_of(view, has)  # (no point at all)
    gb = primary_gbuffer(view.ctx, view.camera, view.scene.object_index)
    known = np.zeros((N, N), bool)
    known[:, : N // 2] = True
    f.color[known] = view.color[known]
    out = fill_holes(copy.copy(f), dataclasses.replace(gb, mask=np.ones((N, N), bool)), pc, known).color
    np.testing.assert_array_equal(out[known], view.color[known])
    edge = np.zeros((N, N), bool)
    edge[:, N // 2] = True  # the first column of holes: from its known neighbours on its surface
    same = edge & (view.obj == np.roll(view.obj, 1, axis=1)) & (view.obj == 0)
    assert same.any() and np.isfinite(out[same]).all() and (out[same] > 0).all()
    # without them: nothing to fill from, the frame stays as it was
    assert (fill_holes(copy.copy(f), dataclasses.replace(gb, mask=np.ones((N, N), bool)), pc).color == f.color).all()


def test_background_holes_show_the_world_itself():
    """``gbuffer.background_radiance``: what a camera ray through a pixel centre that meets nothing sees,
    as the renderer counts it: the world, and the lights camera rays see."""
    from ilv_engine.render_cache.gbuffer import background_radiance

    sky = np.float32([0.2, 0.3, 0.5])
    seen = []

    class Lights:
        environment = types.SimpleNamespace(is_black=False, radiance=lambda d: np.tile(sky, (len(d), 1)))

        def intersect(self, o, d, tmax, camera_ray=False):
            seen.append(camera_ray)
            assert np.isinf(tmax).all()
            return np.where((d[:, 0] > 0)[:, None], np.float32(1.0), np.float32(0.0)) * np.ones(3, np.float32)

    cam = Camera.look_at((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), fov_deg=60, width=8, height=4)
    mask = np.zeros((4, 8), bool)
    mask[1, 1] = mask[2, 6] = True
    got = background_radiance(types.SimpleNamespace(lights=Lights()), cam, mask)
    np.testing.assert_allclose(got[0], sky)  # (left of the centre: no light)
    np.testing.assert_allclose(got[1], sky + 1.0)  # (right of it: the stand-in light)
    assert seen == [True]
    assert background_radiance(types.SimpleNamespace(lights=Lights()), cam, np.zeros((4, 8), bool)).shape == (0, 3)


# -- the surface filter's range term (reconstruction.range_guide) ----------------------------------
def _plane(H=32, W=32, obj=2):
    """A G-buffer of one flat wall facing the camera (every pixel on it)."""
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float32)
    return HoleSurface(np.ones((H, W), bool), np.full((H, W), 2.0, np.float32),
                       np.broadcast_to(np.float32([0, 0, 1]), (H, W, 3)).copy(), np.full((H, W), obj, np.int32),
                       np.stack([xs * 0.01, ys * 0.01, np.full_like(xs, -2.0)], -1).astype(np.float32))


def test_the_range_guide_takes_each_pixels_noise_from_its_samples_or_the_frame():
    from ilv_engine.render_cache.reconstruction import RANGE_FLOOR, range_guide

    rng = np.random.default_rng(2)
    H = W = 64
    sigma = 0.3  # one sample's log-luminance noise
    img = np.exp(rng.normal(0.0, sigma, (H, W, 1))).astype(np.float32) * np.ones(3, np.float32)
    count = np.ones((H, W), np.int32)
    count[:4, :4] = 20  # pixels with their own samples: their m2 says a relative variance of 0.5
    lum = img[..., 0] + RANGE_FLOOR
    m2 = np.where(count >= 8, 0.5 * lum ** 2 * (count - 1), 0.0).astype(np.float32)
    count[-1, -1] = 0  # a hole
    obj = np.full((H, W), 2, np.int32)
    g = range_guide(img, count, m2, obj)
    np.testing.assert_allclose(g[..., 0], np.log(lum), atol=1e-6)
    np.testing.assert_allclose(g[:4, :4, 1], 0.5 / 20, rtol=1e-5)
    one = np.median(g[8:, 8:, 1])
    assert one == pytest.approx(sigma ** 2, rel=0.15)  # (the frame's steps: the log-normal's variance)
    assert np.isinf(g[-1, -1, 1])
    # half the pixels on another object each: the steps across objects do not count
    checker = (np.add.outer(np.arange(H), np.arange(W)) % 2).astype(np.int32)
    assert np.isinf(range_guide(img, count, m2, checker)[8:, 8:, 1]).all()  # (no step within one object)
    # too few steps: no range term
    sparse = np.zeros((H, W), np.int32)
    sparse[::9, ::9] = 1
    assert np.isinf(range_guide(img, sparse, m2, obj)[..., 1]).all()
    # ... unless the steps reach the next sample 9 px on, as a sparse frame's fill reaches (112 steps)
    far = range_guide(img, sparse, m2, obj, reach=9)[..., 1]
    assert np.median(far[sparse > 0]) == pytest.approx(sigma ** 2, rel=0.3) and np.isinf(far[sparse == 0]).all()
    assert np.isinf(range_guide(img, sparse, m2, obj, reach=8)[..., 1]).all()


@pytest.mark.parametrize("fill", [False, True])
def test_the_range_term_matches_its_oracle(view, fill):
    from ilv_engine.render_cache.reconstruction import range_guide, surface_fill, surface_filter

    rng = np.random.default_rng(21)
    img, count = noisy_view(view, rng)
    if fill:
        count = np.where(rng.random((N, N)) < 0.3, count + 1, 0).astype(np.int32)
    gb = primary_gbuffer(view.ctx, view.camera, view.scene.object_index)
    m2 = (rng.random((N, N)) * count).astype(np.float32)
    tone = range_guide(img, count, m2, gb.object)
    assert np.isfinite(tone[..., 1]).mean() > 0.25
    keep = (rng.random((N, N)) < 0.05) & (count > 0)
    if fill:
        got = surface_fill(img, count, gb, keep, 2, tone=tone)
        want = oracle.surface_filter(img, count, gb, keep, fill=True, tone=tone)
        np.testing.assert_array_equal(got[1], want[1])
        got, want = got[0], want[0]
    else:
        got = surface_filter(img, count, gb, keep, 2, tone=tone)
        want = oracle.surface_filter(img, count, gb, keep, tone=tone)
    np.testing.assert_allclose(got, want, rtol=5e-5, atol=1e-6)
    plain = surface_filter(img, count, gb, keep, 2) if not fill else surface_fill(img, count, gb, keep, 2)[0]
    assert not np.allclose(got, plain)  # (the term changes something)


def test_the_range_term_keeps_a_shadow_edge_and_still_averages_noise():
    """A sunlit patch beside its shadow (10:1) on one wall, one sample a pixel. Of little noise (5 %)
    the edge stays: without the range term the light spreads 2 px into the shadow. Of much noise
    (log-normal, 1.0) the noise is still averaged (variance down more than 2x)."""
    from ilv_engine.render_cache.reconstruction import range_guide, surface_filter

    rng = np.random.default_rng(6)
    H = W = 32
    gb = _plane(H, W)
    count = np.ones((H, W), np.int32)
    obj = gb.object
    truth = np.where(np.arange(W)[None, :, None] < W // 2, np.float32(1.0), np.float32(0.1)) * np.ones((H, W, 3))
    quiet = (truth * np.exp(rng.normal(0, 0.05, (H, W, 1)))).astype(np.float32)
    zero = np.zeros((H, W), np.float32)
    edged = surface_filter(quiet, count, gb, tone=range_guide(quiet, count, zero, obj))
    blurred = surface_filter(quiet, count, gb)
    shadow = slice(W // 2 + 1, W // 2 + 3)  # the two shadow columns next to the edge
    assert (edged[:, shadow, 0] / 0.1).max() < 1.15
    assert (blurred[:, shadow, 0] / 0.1).mean() > 1.5
    flat = np.full((H, W, 3), 0.5, np.float32)
    noisy = (flat * np.exp(rng.normal(0, 1.0, (H, W, 1)))).astype(np.float32)
    out = surface_filter(noisy, count, gb, tone=range_guide(noisy, count, zero, obj))
    assert np.log(out[..., 0]).var() < 0.5 * np.log(noisy[..., 0]).var()


def test_a_sparse_frames_holes_take_no_blotch_from_a_firefly_and_keep_a_shadow_edge():
    """A sparse frame (6 % of the pixels, one sample each) on one wall. A single sample 300x too bright
    (a caustic path's firefly) spread over ~60 holes at 17x their value (relMSE of the frame 2.4);
    with the hole guide (the holes' own geometric-mean guess as their range term) none of them is
    above 2x, and the holes still average the noise. A sunlit patch beside its shadow (10:1, 5 %
    noise): the holes of the shadow next to the edge take no light across it."""
    from ilv_engine.render_cache.reconstruction import hole_guide, range_guide, sparse_reach, surface_fill

    rng = np.random.default_rng(9)
    H = W = 64
    gb = _plane(H, W)
    count = (rng.random((H, W)) < 0.06).astype(np.int32)
    radius, sigma = sparse_reach(count.mean())
    zero = np.zeros((H, W), np.float32)
    truth = np.full((H, W, 3), 0.5, np.float32)
    img = (truth * np.exp(rng.normal(0, 0.3, (H, W, 1)) - 0.045)).astype(np.float32) * (count > 0)[..., None]
    ys, xs = np.nonzero(count)
    k = np.argmin((ys - H // 2) ** 2 + (xs - W // 2) ** 2)
    img[ys[k], xs[k]] = 150.0
    tone = range_guide(img, count, zero, gb.object, reach=radius)
    plain, _ = surface_fill(img, count, gb, radius=radius, sigma=sigma)
    guided, unreached = surface_fill(img, count, gb, radius=radius, sigma=sigma, tone=tone)
    holes = (count == 0) & ~unreached
    assert (plain[holes, 0] > 5.0).sum() > 20  # (the blotch this guards against)
    assert guided[holes, 0].max() < 1.5  # (3x the truth; the noise of a few samples lifts the worst to 0.9)
    away = holes & (np.hypot(*np.mgrid[0:H, 0:W] - np.array([ys[k], xs[k]])[:, None, None]) > 12)
    assert guided[away, 0].mean() == pytest.approx(0.5, rel=0.05)  # (unbiased away from it)
    assert guided[away, 0].std() < 0.3 * 0.5  # (one sample's noise is 0.3: the holes average several)
    # the guide: reached holes take a finite tone, the samples keep theirs
    g = hole_guide(tone, count, gb, radius=radius, sigma=sigma)
    assert np.isfinite(g[holes, 1]).all() and np.array_equal(g[count > 0], tone[count > 0])
    # a shadow edge: the holes of its two shadow columns next to it stay dark
    edge = np.where(np.arange(W)[None, :, None] < W // 2, np.float32(1.0), np.float32(0.1)) * np.ones((H, W, 3))
    quiet = (edge * np.exp(rng.normal(0, 0.05, (H, W, 1)))).astype(np.float32) * (count > 0)[..., None]
    tone = range_guide(quiet, count, zero, gb.object, reach=radius)
    shadow = np.zeros((H, W), bool)
    shadow[:, W // 2:W // 2 + 2] = True
    shadow &= count == 0
    kept, _ = surface_fill(quiet, count, gb, radius=radius, sigma=sigma, tone=tone)
    blurred, _ = surface_fill(quiet, count, gb, radius=radius, sigma=sigma)
    assert (blurred[shadow, 0] / 0.1).mean() > 2.0
    assert (kept[shadow, 0] / 0.1).mean() < 1.3


def test_the_range_term_of_noiseless_pixels_is_finite():
    """Pixels of 8 to 15 identical samples (m2 = 0: black corners, an emitter) have a variance of 0:
    two of one value weigh as without the term, two of different values not at all; never NaN."""
    from ilv_engine.render_cache.reconstruction import range_guide, surface_filter

    H = W = 16
    gb = _plane(H, W)
    img = np.zeros((H, W, 3), np.float32)
    img[:, W // 2:] = 2.0
    count = np.full((H, W), 10, np.int32)
    zero = np.zeros((H, W), np.float32)
    tone = range_guide(img, count, zero, gb.object)
    assert (tone[..., 1] == 0).all()
    out = surface_filter(img, count, gb, tone=tone)
    assert np.isfinite(out).all()
    np.testing.assert_allclose(out, img, atol=1e-6)  # (each side keeps its value: no step is crossed)
    assert not np.allclose(surface_filter(img, count, gb), img)  # (without the term the step is blurred)
