"""Edge-aware hole filling (Walter, Drettakis, Greenberg 2002, section 4): the render cache's empty pixels.

Pixels left without a point after reprojection and depth culling are filled from their
neighbours: a 3x3 filter with weights 4 (centre), 2 (edges) and 1 (corners) over the pixels
that have points, and where the 3x3 finds none a 7x7 box prefilter. Pixels farther than that
from every point (a sparse first picture, a wide disocclusion) are filled by growing the
filled region: 7x7 box passes, each from the colours of the pass before, until every pixel
has a colour (at most 16 passes).

With the surface each hole shows (the frame's ``gbuffer.primary_gbuffer``) the fill
never crosses surfaces (issue 14): a hole takes colour only from neighbours on its own surface,
``_same_surface`` (the same object, normals within acos(0.9) = 26 degrees, the depth within 5 %
or the neighbour on the hole's tangent plane within 1 % of its depth; a background hole only from
background). The 3x3 and 7x7 filters keep their weights over those neighbours; beyond them the
fill grows one pixel a ring, each ring's pixels from the compatible pixels filled before it
(a breadth-first flood, each hole visited once per newly filled neighbour: O(pixels), where the
7x7 growth passes cost O(holes x passes x 49)). What no compatible pixel reaches is flooded the
same way from any neighbour (the plain fill's rule). ``frame.unfilled`` marks the holes with no
compatible point within their 7x7 (their colour is a guess from farther away, or from another
surface): the session samples them first.

Kernels (``jit``); their numpy definitions are the test oracles ``tests/core/oracles/render_cache.py``.
"""
from __future__ import annotations

import logging

import numpy as np

from .. import jit

log = logging.getLogger("ilv_preview")

SAME_NORMAL = 0.9   # |n_p . n_q| at least this: the same surface (26 degrees)
SAME_DEPTH = 0.05   # |d_q - d_p| within this share of the hole's depth d_p: the same surface ...
SAME_PLANE = 0.01   # ... or the neighbour within this share of d_p of the hole's tangent plane (a grazing floor)
UNKNOWN, BACKGROUND, SURFACE = 0, 1, 2  # a pixel's surface kind (UNKNOWN: a hole not traced)


def fill_holes(frame, surface=None, points=None, known=None):
    """Fill the pixels of ``frame`` (a ``reproject.Frame``) without a point from their neighbours.

    ``surface`` (a ``gbuffer.HoleSurface`` of the holes) and ``points`` (the ``PointCache`` whose
    slots ``frame.point`` holds: its objects, normals and positions): fill each hole only from its
    own surface (module docstring). Without them the fill is blind, as it always was. Sets
    ``frame.unfilled`` ((H, W) bool, all False for the blind fill). ``known`` ((H, W) bool, optional,
    with ``surface``): pixels without a point that hold a colour already (``reconstruction.surface_fill``'s):
    sources, not holes, their surface ``surface``'s (its mask must cover them)."""
    has = ~frame.empty
    if known is not None and surface is not None:
        has = has | known
    H, W = has.shape
    n_holes = int(has.size - has.sum())
    unfilled = np.zeros((H, W), bool)
    frame.unfilled = unfilled
    if surface is not None and not _fits(surface, points, H, W):
        surface = None
    if n_holes == 0 or n_holes == has.size:  # nothing to fill, or nothing to fill from
        if surface is not None:
            unfilled |= ~has
        return frame
    color = np.array(frame.color, np.float32, order="C")  # a copy: the frame's colours are the points'
    if surface is None:
        _fill_kernel(color, has)
    else:
        _surface_fill_kernel(color, has, np.ascontiguousarray(frame.point, np.int64),
                             np.ascontiguousarray(frame.depth, np.float32), points.object, points.normal,
                             points.position, np.ascontiguousarray(surface.mask, np.bool_),
                             np.ascontiguousarray(surface.depth, np.float32),
                             np.ascontiguousarray(surface.normal, np.float32),
                             np.ascontiguousarray(surface.object, np.int32),
                             np.ascontiguousarray(surface.position, np.float32),
                             np.float32(SAME_NORMAL), np.float32(SAME_DEPTH), np.float32(SAME_PLANE), unfilled)
    frame.color = color
    return frame


def _fits(surface, points, H, W):
    """Whether ``surface`` and ``points`` describe an (H, W) frame (else the blind fill, logged)."""
    if points is None:
        log.warning("fill_holes: a hole surface without the point cache; filling blind")
        return False
    shapes = (surface.mask.shape, surface.depth.shape, surface.object.shape, surface.normal.shape[:2],
              surface.position.shape[:2])
    if any(tuple(s) != (H, W) for s in shapes):
        log.warning("fill_holes: hole surface of shape %s for a %d x %d frame; filling blind", surface.depth.shape, W, H)
        return False
    return True


@jit.helper
def _window_sum(color, mask, y, x, radius, tent):
    """Colour sum and weight over the ``mask`` pixels within ``radius`` of (y, x): weights 1, or with
    ``tent`` (2 - |dy|) (2 - |dx|) (4 at the centre, 2 at the edges, 1 at the corners for radius 1)."""
    H, W = mask.shape
    r = g = b = den = np.float32(0.0)
    for yy in range(max(y - radius, 0), min(y + radius + 1, H)):
        for xx in range(max(x - radius, 0), min(x + radius + 1, W)):
            if mask[yy, xx]:
                w = np.float32((2 - abs(yy - y)) * (2 - abs(xx - x))) if tent else np.float32(1.0)
                r += w * color[yy, xx, 0]
                g += w * color[yy, xx, 1]
                b += w * color[yy, xx, 2]
                den += w
    return r, g, b, den


@jit.kernel
def _fill_kernel(color, has):
    """``fill_holes`` in place: the 3x3 weighted filter, the 7x7 box where it finds nothing, then
    7x7 growth passes (each from the colours of the pass before) until every pixel is filled."""
    H, W = has.shape
    known = has.copy()
    left = np.zeros((H, W), np.bool_)
    n_left = 0
    for y in range(H):
        for x in range(W):
            if has[y, x]:
                continue
            r, g, b, den = _window_sum(color, has, y, x, 1, True)
            if den == 0:
                r, g, b, den = _window_sum(color, has, y, x, 3, False)
            if den > 0:  # (writing into the hole now is safe: these filters read points only)
                known[y, x] = True
                color[y, x, 0], color[y, x, 1], color[y, x, 2] = r / den, g / den, b / den
            else:
                left[y, x] = True
                n_left += 1
    ys = np.empty(n_left, np.int64)
    xs = np.empty(n_left, np.int64)
    k = 0
    for y in range(H):
        for x in range(W):
            if left[y, x]:
                ys[k], xs[k] = y, x
                k += 1
    new = np.zeros((n_left, 3), np.float32)
    for _ in range(16):
        if k == 0:
            break
        got = np.zeros(k, np.bool_)
        n_got = 0
        for i in range(k):
            y, x = ys[i], xs[i]
            r, g, b, den = _window_sum(color, known, y, x, 3, False)
            if den > 0:
                new[i, 0], new[i, 1], new[i, 2] = r / den, g / den, b / den
                got[i] = True
                n_got += 1
        if n_got == 0:
            break
        j = 0
        for i in range(k):
            if got[i]:
                color[ys[i], xs[i], 0], color[ys[i], xs[i], 1], color[ys[i], xs[i], 2] = new[i, 0], new[i, 1], new[i, 2]
                known[ys[i], xs[i]] = True
            else:
                ys[j], xs[j] = ys[i], xs[i]
                j += 1
        k = j


@jit.kernel
def _pack_surfaces(ys, xs, radius, point, fdepth, p_obj, p_nrm, p_pos, s_mask, s_depth, s_nrm, s_obj, s_pos, at, rec,
                   rec_obj, count):
    """Pack the surface of every pixel within ``radius`` of the pixels (ys, xs) into a record, once:
    ``at[y, x]`` its index (-1: none yet), ``rec[j]`` = (normal, depth, position, kind), ``rec_obj[j]``
    its object; a point's from its slot (a zero normal: background), a hole's from its traced
    surface (not traced: UNKNOWN; no hit: BACKGROUND). Records from ``count`` on, in the order met;
    returns the new count. Every surface test then reads two small contiguous arrays, not a point's
    slot in five arrays of the cache and the hole's in five images."""
    H, W = point.shape
    j = count
    for k in range(len(ys)):
        y, x = ys[k], xs[k]
        for yy in range(max(y - radius, 0), min(y + radius + 1, H)):
            for xx in range(max(x - radius, 0), min(x + radius + 1, W)):
                if at[yy, xx] >= 0:
                    continue
                at[yy, xx] = j
                i = point[yy, xx]
                if i >= 0:
                    nx, ny, nz = p_nrm[i, 0], p_nrm[i, 1], p_nrm[i, 2]
                    rec[j, 0], rec[j, 1], rec[j, 2], rec[j, 3] = nx, ny, nz, fdepth[yy, xx]
                    rec[j, 4], rec[j, 5], rec[j, 6] = p_pos[i, 0], p_pos[i, 1], p_pos[i, 2]
                    rec[j, 7] = BACKGROUND if nx == 0 and ny == 0 and nz == 0 else SURFACE
                    rec_obj[j] = p_obj[i]
                else:
                    d = s_depth[yy, xx]
                    rec[j, 0], rec[j, 1], rec[j, 2], rec[j, 3] = s_nrm[yy, xx, 0], s_nrm[yy, xx, 1], s_nrm[yy, xx, 2], d
                    rec[j, 4], rec[j, 5], rec[j, 6] = s_pos[yy, xx, 0], s_pos[yy, xx, 1], s_pos[yy, xx, 2]
                    rec[j, 7] = UNKNOWN if not s_mask[yy, xx] else (SURFACE if np.isfinite(d) else BACKGROUND)
                    rec_obj[j] = s_obj[yy, xx]
                j += 1
    return j


@jit.helper
def _same_surface(kp, op, mx, my, mz, dp, px, py, pz, kq, oq, nx, ny, nz, dq, qx, qy, qz, same_normal, same_depth,
                  same_plane):
    """Whether a pixel (kind ``kq``, object ``oq``, normal n, depth ``dq``, position q) lies on the
    surface of a hole (kind ``kp``, object ``op``, normal m, depth ``dp``, position p) (module
    docstring): an untraced hole takes any, a background one only background, a surface one a
    surface of its object with the normal within ``same_normal`` and the depth within
    ``same_depth`` or q within ``same_plane`` of its tangent plane (shares of ``dp``)."""
    if kp == UNKNOWN:
        return True
    if kp == BACKGROUND:
        return kq == BACKGROUND
    if kq != SURFACE or oq != op:
        return False
    if abs(mx * nx + my * ny + mz * nz) < same_normal:
        return False
    if abs(dq - dp) <= same_depth * dp:
        return True
    plane = mx * (qx - px) + my * (qy - py) + mz * (qz - pz)
    return abs(plane) <= same_plane * dp


@jit.kernel
def _surface_windows(color, mask, ys, xs, radius, tent, blind, at, rec, rec_obj, same_normal, same_depth, same_plane,
                     out):
    """``out[k]`` = (r, g, b, weight): ``_window_sum`` of hole (ys[k], xs[k]) over the ``mask`` pixels
    on its surface (``_same_surface`` of the packed records ``at`` / ``rec``; any, with ``blind``).
    One call a batch of holes: the per-hole work passes no array (numba counts the references of
    the arrays a helper takes, at every call)."""
    H, W = mask.shape
    for k in range(len(ys)):
        y, x = ys[k], xs[k]
        p = at[y, x]
        kp, op = rec[p, 7], rec_obj[p]
        mx, my, mz, dp = rec[p, 0], rec[p, 1], rec[p, 2], rec[p, 3]
        px, py, pz = rec[p, 4], rec[p, 5], rec[p, 6]
        any_surface = blind or kp == UNKNOWN
        r = g = b = den = np.float32(0.0)
        for yy in range(max(y - radius, 0), min(y + radius + 1, H)):
            for xx in range(max(x - radius, 0), min(x + radius + 1, W)):
                if not mask[yy, xx]:
                    continue
                if not any_surface:
                    q = at[yy, xx]
                    if not _same_surface(kp, op, mx, my, mz, dp, px, py, pz, rec[q, 7], rec_obj[q], rec[q, 0],
                                         rec[q, 1], rec[q, 2], rec[q, 3], rec[q, 4], rec[q, 5], rec[q, 6], same_normal,
                                         same_depth, same_plane):
                        continue
                w = np.float32((2 - abs(yy - y)) * (2 - abs(xx - x))) if tent else np.float32(1.0)
                r += w * color[yy, xx, 0]
                g += w * color[yy, xx, 1]
                b += w * color[yy, xx, 2]
                den += w
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = r, g, b, den


@jit.kernel
def _surface_fill_kernel(color, known_in, point, fdepth, p_obj, p_nrm, p_pos, s_mask, s_depth, s_nrm, s_obj, s_pos,
                         same_normal, same_depth, same_plane, unfilled):
    """``fill_holes`` with surfaces, in place, on the list of holes (raster order): the 3x3 tent of
    each, then the 7x7 box of those it left (where their 7x7 holds any point: ``_count7``), both
    over the points on the hole's surface (these read points only: the order of the holes does not
    matter); then the flood over compatible pixels, then the blind flood (``_flood``). The surfaces
    of the holes and of their 3x3 (7x7 where that filter runs) are packed first
    (``_pack_surfaces``). ``unfilled``: the holes the filters left. ``known_in``: the pixels with a
    colour (a point, or a colour already filled: its surface from the hole surfaces)."""
    H, W = point.shape
    has = np.empty((H, W), np.bool_)
    n_holes = 0
    for y in range(H):
        for x in range(W):
            has[y, x] = point[y, x] >= 0 or known_in[y, x]
            n_holes += not has[y, x]
    ys = np.empty(n_holes, np.int32)
    xs = np.empty(n_holes, np.int32)
    k = 0
    for y in range(H):
        for x in range(W):
            if not has[y, x]:
                ys[k], xs[k] = y, x
                k += 1
    at = np.full((H, W), -1, np.int32)
    rec = np.empty((H * W, 8), np.float32)
    rec_obj = np.empty(H * W, np.int32)
    n_rec = 0
    sums = np.empty((n_holes, 4), np.float32)
    known = has.copy()
    for radius in (1, 3):
        if radius == 3:  # the 7x7 box for the holes the 3x3 left, where their 7x7 holds a point
            near = _count7(has)
            m = 0
            for h in range(k):
                if near[ys[h], xs[h]] > 0:
                    ys[m], xs[m] = ys[h], xs[h]
                    m += 1
            k = m
        n_rec = _pack_surfaces(ys[:k], xs[:k], radius, point, fdepth, p_obj, p_nrm, p_pos, s_mask, s_depth, s_nrm,
                               s_obj, s_pos, at, rec, rec_obj, n_rec)
        _surface_windows(color, has, ys[:k], xs[:k], radius, radius == 1, False, at, rec, rec_obj, same_normal,
                         same_depth, same_plane, sums)
        m = 0
        for h in range(k):  # commit (the holes left stay in ys / xs, in raster order)
            y, x, den = ys[h], xs[h], sums[h, 3]
            if den > 0:
                color[y, x, 0], color[y, x, 1], color[y, x, 2] = sums[h, 0] / den, sums[h, 1] / den, sums[h, 2] / den
                known[y, x] = True
            else:
                ys[m], xs[m] = y, x
                m += 1
        k = m
        if radius == 1 and k == 0:
            return
    n_left = 0
    for y in range(H):  # the holes left (raster order; those without a point in their 7x7 too)
        for x in range(W):
            if not known[y, x]:
                unfilled[y, x] = True
                ys[n_left], xs[n_left] = y, x
                n_left += 1
    if n_left == 0:
        return
    left_y, left_x = ys[:n_left], xs[:n_left]
    stamp = np.zeros((H, W), np.int32)  # the ring a pixel was queued for (both floods: the rings count on)
    ring = 0
    for blind in (False, True):
        ring = _flood(color, known, left_y, left_x, blind, stamp, ring, at, rec, rec_obj, same_normal, same_depth,
                      same_plane)


@jit.helper
def _flood(color, known, left_y, left_x, blind, stamp, ring, at, rec, rec_obj, same_normal, same_depth, same_plane):
    """Grow the known pixels into the holes ``left_*`` a ring at a time: each ring's holes take the
    tent-weighted (2 edges, 1 corners) mean of their known 8-neighbours on their surface (any, when
    ``blind``) known before the ring (``_surface_windows``); only the neighbours of pixels just
    filled are looked at again. ``stamp``: the ring each pixel was last queued for, the rings
    numbered on from ``ring``; returns the last."""
    H, W = known.shape
    n = len(left_y)
    cur_y = np.empty(n, np.int32)
    cur_x = np.empty(n, np.int32)
    nxt_y = np.empty(n, np.int32)
    nxt_x = np.empty(n, np.int32)
    sums = np.empty((n, 4), np.float32)
    ring += 1
    m = 0
    for i in range(n):  # the first ring: the holes next to a known pixel
        y, x = left_y[i], left_x[i]
        if known[y, x]:
            continue
        for yy in range(max(y - 1, 0), min(y + 2, H)):
            for xx in range(max(x - 1, 0), min(x + 2, W)):
                if known[yy, xx] and stamp[y, x] != ring:
                    stamp[y, x] = ring
                    cur_y[m], cur_x[m] = y, x
                    m += 1
    while m > 0:
        _surface_windows(color, known, cur_y[:m], cur_x[:m], 1, True, blind, at, rec, rec_obj, same_normal,
                         same_depth, same_plane, sums)
        ring += 1
        for i in range(m):
            den = sums[i, 3]
            if den > 0:
                y, x = cur_y[i], cur_x[i]
                color[y, x, 0], color[y, x, 1], color[y, x, 2] = sums[i, 0] / den, sums[i, 1] / den, sums[i, 2] / den
                known[y, x] = True
        k = 0
        for i in range(m):  # (after every commit: a pixel filled in this ring is not queued again)
            if not sums[i, 3] > 0:
                continue
            y, x = cur_y[i], cur_x[i]
            for yy in range(max(y - 1, 0), min(y + 2, H)):
                for xx in range(max(x - 1, 0), min(x + 2, W)):
                    if not known[yy, xx] and stamp[yy, xx] != ring:
                        stamp[yy, xx] = ring
                        nxt_y[k], nxt_x[k] = yy, xx
                        k += 1
        cur_y, nxt_y = nxt_y, cur_y
        cur_x, nxt_x = nxt_x, cur_x
        m = k
    return ring


@jit.helper
def _count7(has):
    """How many points each pixel's 7x7 window holds (two running sums, zero outside the image)."""
    H, W = has.shape
    rows = np.zeros((H, W), np.int32)
    for y in range(H):
        run = 0
        for x in range(min(3, W)):
            run += has[y, x]
        for x in range(W):
            if x + 3 < W:
                run += has[y, x + 3]
            if x - 4 >= 0:
                run -= has[y, x - 4]
            rows[y, x] = run
    out = np.zeros((H, W), np.int32)
    for x in range(W):
        run = 0
        for y in range(min(3, H)):
            run += rows[y, x]
        for y in range(H):
            if y + 3 < H:
                run += rows[y + 3, x]
            if y - 4 >= 0:
                run -= rows[y - 4, x]
            out[y, x] = run
    return out
