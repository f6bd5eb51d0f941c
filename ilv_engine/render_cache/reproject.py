"""Reprojection, depth culling and hole filling (Walter et al. 1999, sections 3-4; 2002).

Each frame every cached point is projected with the new camera and z-buffered
(the nearest point wins a pixel). A point whose surface now faces away from the
camera is dropped first: it lies on the far side of a surface seen from behind
(the inside of a thin wall seen from outside), where the camera sees the other
side, whose shading the point does not know. A point that won its pixel but lies much
farther than the average depth of its 3x3 neighbourhood is an occluded point seen
through a gap between nearer points, and is culled (unless it was computed for the
last frame or for the current view: those are right by construction, silhouettes
included, where the average mixes near and far depths). Such fresh points also cull
older points in their 3x3 neighbourhood that lie farther than they do. A background point
(a pixel that saw no surface, kept 1e4 scene sizes away) is culled only when most of its
neighbours lie in front of it: a single near neighbour would pull the average below it. Pixels left without a point
are filled from their neighbours: a 3x3 filter with weights 4 (centre), 2 (edges)
and 1 (corners) over the pixels that have points, and where the 3x3 finds none a
7x7 box prefilter (Walter, Drettakis, Greenberg 2002).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import jit
from ..camera import inverse4, project
from .points import MAX_AGE

ISOLATED = 3  # points in its 3x3 (itself included) below which an older point is ray-tested
CHUNKS = 8  # runs of slots / bands of rows the compiled passes split into (see jit.in_turns)
NO_VIEW = np.iinfo(np.int64).min  # ``view=None`` in the compiled kernels (no point has this view id)


@dataclass
class Frame:
    """The reprojected image; pixels without a point have ``point == -1``."""

    color: np.ndarray    # (H, W, 3) float32 (holes filled by ``fill_holes``)
    depth: np.ndarray    # (H, W) float32, inf where empty
    point: np.ndarray    # (H, W) int64 slot of the winning point, -1 where empty
    age: np.ndarray      # (H, W) uint8, MAX_AGE where empty
    weight: np.ndarray   # (H, W) float32 ILV weight W of the point (0 where empty)
    count: np.ndarray    # (H, W) int32 points that projected into the pixel (before z-test)

    @property
    def empty(self):
        return self.point < 0


def _neighbour_sum(a, weights):
    """Sum over the 3x3 neighbourhood with a 3x3 weight table (zero padding).

    Separable tables (an outer product of one 3-tap row with itself, as every table used
    here is) take two 3-tap passes; others the nine shifted products.
    """
    wt = np.asarray(weights, np.float32)
    row = wt[1]
    if row[1] != 0 and np.allclose(np.outer(row, row) / row[1], wt):
        t = row / np.sqrt(row[1])
        return separable_taps(separable_taps(np.asarray(a, np.float32), t, 0), t, 1)
    H, W = a.shape[:2]
    pad = np.pad(a, ((1, 1), (1, 1)) + ((0, 0),) * (a.ndim - 2))
    out = np.zeros_like(a, dtype=np.float32)
    for dy in range(3):
        for dx in range(3):
            w = wt[dy][dx]
            if w:
                out += w * pad[dy:dy + H, dx:dx + W]
    return out


def separable_taps(a, taps, axis):
    """Filter ``a`` along ``axis`` (0: y, 1: x) with odd-length ``taps`` (centre in the middle), zero padding."""
    r = len(taps) // 2
    out = a * np.float32(taps[r])
    n = a.shape[axis]
    for k in range(1, min(r, n - 1) + 1):
        lo = [slice(None)] * a.ndim
        hi = [slice(None)] * a.ndim
        lo[axis], hi[axis] = slice(0, n - k), slice(k, n)
        lo, hi = tuple(lo), tuple(hi)
        if taps[r - k]:
            out[hi] += np.float32(taps[r - k]) * a[lo]   # the neighbour k before
        if taps[r + k]:
            out[lo] += np.float32(taps[r + k]) * a[hi]   # the neighbour k after
    return out


def _min3x3(a):
    """Minimum over each pixel's 3x3 neighbourhood (inf outside the image)."""
    m = a.copy()
    m[1:] = np.minimum(m[1:], a[:-1])
    m[:-1] = np.minimum(m[:-1], a[1:])
    out = m.copy()
    out[:, 1:] = np.minimum(out[:, 1:], m[:, :-1])
    out[:, :-1] = np.minimum(out[:, :-1], m[:, 1:])
    return out


def _box(a, radius, axis):
    """Box sum of width 2 radius + 1 along ``axis`` by a running sum (zero padding)."""
    n = a.shape[axis]
    c = np.cumsum(a, axis=axis, dtype=np.float32)
    c = np.concatenate([np.zeros_like(np.take(c, [0], axis=axis)), c], axis=axis)
    hi = np.minimum(np.arange(n) + radius + 1, n)
    lo = np.maximum(np.arange(n) - radius, 0)
    return np.take(c, hi, axis=axis) - np.take(c, lo, axis=axis)


def _nearer_neighbours(depth, has, factor):
    """How many of each pixel's 3x3 neighbours (itself not counted) hold a point nearer than its depth / factor."""
    H, W = depth.shape
    pad = np.pad(np.where(has, depth, np.float32(np.inf)).astype(np.float32), 1, constant_values=np.inf)
    n = np.zeros((H, W), np.int32)
    for dy in range(3):
        for dx in range(3):
            if dy != 1 or dx != 1:
                n += pad[dy:dy + H, dx:dx + W] * factor < depth
    return n


def _facing(camera, position, normal):
    """n . (p - eye) for perspective cameras, n . view direction for orthographic ones: > 0 where a
    point's stored normal (the side it was seen from) faces away from ``camera``."""
    cam_to_world = inverse4(camera.view_matrix)
    nx, ny, nz = normal[:, 0], normal[:, 1], normal[:, 2]
    if camera.is_ortho:
        v = (-cam_to_world[:3, 2]).astype(np.float32)  # the view direction
        return nx * v[0] + ny * v[1] + nz * v[2]
    e = cam_to_world[:3, 3].astype(np.float32)  # n . (p - eye), written out
    return nx * (position[:, 0] - e[0]) + ny * (position[:, 1] - e[1]) + nz * (position[:, 2] - e[2])


def reproject(points, camera, depth_tolerance=0.1, view=None, occluded=None, suspect=None):
    """Project the live points of ``points`` (a PointCache) into ``camera``; z-buffer and depth-cull them.

    ``view``: the id of the current camera view; points computed for it are never culled.
    ``occluded`` (optional): ``occluded(camera, positions, normals) -> bool`` tells whether something
    hides each position from the camera (a ray test). It is asked only about older points
    whose 3x3 neighbourhood holds points of another orientation (edges and corners, where
    depth cannot tell a point just behind a wall's edge from a visible one: a corner seen
    from outside).

    ``suspect`` (optional, with ``occluded``): ``(region, before)``, an (H, W) bool image and a view
    id; points in that region computed before that view are ray-tested too (the places where a
    scene edit may have put an object in front of them, see ``edits``).

    Every slot of the cache is projected, dead or alive (the cache is nearly full after a few
    frames, and gathering the live ones first cost more than projecting the rest).
    """
    if jit.enabled():
        return _reproject_compiled(points, camera, depth_tolerance, view, occluded, suspect)
    H, W = camera.height, camera.width
    npx = H * W
    depth_img = np.full(npx, np.inf, np.float32)
    point_img = np.full(npx, -1, np.int64)
    count = np.zeros(npx, np.int32)
    if points.alive.any():
        px, py, depth = project(camera, points.position)
        near = 0.0 if camera.is_ortho else 1e-6
        # comparisons with NaN are false, so non-finite projections drop out here too
        ok = points.alive & (px >= 0) & (px < W) & (py >= 0) & (py < H) & (depth > near) & (depth < np.inf)
        ok &= _facing(camera, points.position, points.normal) <= 0
        # a mixed point (a silhouette pixel's average of two surfaces) serves only its own view
        ok &= ~(points.mixed & ((points.view != view) if view is not None else True))
        slots = np.flatnonzero(ok)
        pix = py[slots].astype(np.int64) * W + px[slots].astype(np.int64)  # floor: both are >= 0
        depth = depth[slots]
        count = np.bincount(pix, minlength=npx).astype(np.int32)
        # a point computed for the current view was hit by its own pixel's ray: it wins that pixel
        zkey = depth if view is None else np.where(points.view[slots] == view, np.float32(-1.0), depth)
        zbuf = np.full(npx, np.inf, np.float32)
        np.minimum.at(zbuf, pix, zkey)
        win = np.flatnonzero(zkey <= zbuf[pix])
        wpix = pix[win]
        np.minimum.at(depth_img, wpix, depth[win])
        point_img[wpix] = slots[win]
        # ties (equal depth, or several points of the current view): the youngest point of the pixel
        tie = np.bincount(wpix, minlength=npx)[wpix] > 1
        if tie.any():
            tw = win[tie]
            tpix, tage = pix[tw], points.age[slots[tw]]
            youngest = np.full(npx, MAX_AGE + 1, np.int16)
            np.minimum.at(youngest, tpix, tage)
            sel = tw[tage == youngest[tpix]]
            point_img[pix[sel]] = slots[sel]
    depth2 = depth_img.reshape(H, W)
    point2 = point_img.reshape(H, W)
    # depth culling: farther than the 3x3 neighbourhood's average depth by more than the tolerance
    has = point2 >= 0
    dsum = _neighbour_sum(np.where(has, depth2, 0.0).astype(np.float32), ((1, 1, 1), (1, 1, 1), (1, 1, 1)))
    dcnt = _neighbour_sum(has.astype(np.float32), ((1, 1, 1), (1, 1, 1), (1, 1, 1)))
    avg = dsum / np.maximum(dcnt, 1)
    # points computed for the previous frame (age 0) are exempt: shot through their own pixel, they
    # are right at silhouettes, where the average mixes near and far depths (else they would be
    # culled and recomputed forever there)
    slot = np.where(has, point2, 0)
    fresh = has & ((points.age[slot] == 0) | ((points.view[slot] == view) if view is not None else False))
    factor = np.float32(1.0 + depth_tolerance)
    behind = depth2 > avg * factor
    # a background point (no normal) lies 1e4 scene sizes away: one near neighbour alone pulls the
    # average below it (an old point among background, or a surface's last sample at its edge), and
    # the background around that one point would be culled and filled with its colour. It is
    # culled only when most of its neighbours lie clearly in front of it.
    nrm = np.where(has[..., None], np.take(points.normal, slot, axis=0), np.float32(0.0))
    background = has & (np.einsum("hwc,hwc->hw", nrm, nrm) == 0)
    if background.any():
        behind = np.where(background, 2 * _nearer_neighbours(depth2, has, factor) > dcnt - 1, behind)
    culled = has & ~fresh & behind & (dcnt >= 3)
    # ... and a fresh point occludes older points in its 3x3 neighbourhood that lie farther: where a
    # surface without cached points (the outside of a wall the camera moved past) now hides older
    # points, its first few samples are too sparse for the average test above
    near_fresh = _min3x3(_min3x3(np.where(fresh, depth2, np.inf).astype(np.float32)))
    culled |= has & ~fresh & (depth2 > near_fresh * (1.0 + depth_tolerance))
    if occluded is not None:
        around = _neighbour_sum(nrm, ((1, 1, 1), (1, 1, 1), (1, 1, 1)))  # the neighbourhood's normals
        # mean cosine between a point's normal and its neighbours' (background points, without a
        # normal, count as disagreeing): below 0.9 at edges, corners and silhouettes
        agree = np.einsum("hwc,hwc->hw", around, nrm) / np.maximum(dcnt, 1)
        # ... and a point nearly alone in its 3x3 (a few old points among holes): the surface that hides
        # it may have no cached points yet (the outside of a wall that just came into view), and
        # hole filling would spread its colour over that surface
        doubt = (agree < 0.9) | (dcnt < ISOLATED)
        if suspect is not None:
            region, before = suspect
            doubt |= region & (points.view[slot] < before)
        ask = has & ~fresh & ~culled & doubt & (np.einsum("hwc,hwc->hw", nrm, nrm) > 0)
        if ask.any():
            hidden = np.zeros((H, W), bool)
            hidden[ask] = occluded(camera, points.position[point2[ask]], nrm[ask])
            culled |= hidden
    point2 = np.where(culled, -1, point2)
    depth2 = np.where(culled, np.inf, depth2).astype(np.float32)
    has = point2 >= 0
    slot = np.where(has, point2, 0)
    color = np.where(has[..., None], np.take(points.radiance, slot, axis=0), np.float32(0.0))
    age = np.where(has, points.age[slot], np.uint8(MAX_AGE))
    weight = np.where(has, points.weight[slot], np.float32(0.0))
    return Frame(color, depth2, point2, age, weight, count.reshape(H, W))


# --- the compiled form (``jit``): the same passes as one loop over the points and two over the pixels

@jit.kernel
def _zbuffer_kernel(position, normal, alive, mixed, pview, age, m, vz, e, ortho, half_w, half_h, near,
                    view, point_img, depth_img, count, zbest, abest, width, height, lo, hi):
    """Project and z-buffer every slot; the numpy form's rules: the key is the depth, or -1 for a
    point of the current view; among a pixel's points with the smallest key the youngest wins
    (the last slot of those), and the pixel's depth is the smallest depth among that key's points.
    Slots ``lo`` to ``hi``; ``zbest`` and ``abest`` receive each pixel's key and age."""
    one = np.float32(1.0)
    tiny = np.float32(1e-12)
    for i in range(lo, hi):
        if not alive[i]:
            continue
        x, y, z = position[i, 0], position[i, 1], position[i, 2]
        cx = x * m[0, 0] + y * m[0, 1] + z * m[0, 2] + m[0, 3]
        cy = x * m[1, 0] + y * m[1, 1] + z * m[1, 2] + m[1, 3]
        w = x * m[3, 0] + y * m[3, 1] + z * m[3, 2] + m[3, 3]
        d = -(x * vz[0] + y * vz[1] + z * vz[2] + vz[3])
        if not abs(w) > tiny:
            w = tiny
        px = (cx / w + one) * half_w
        py = (one - cy / w) * half_h
        if not (px >= 0 and px < width and py >= 0 and py < height and d > near and d < np.inf):
            continue
        nx, ny, nz = normal[i, 0], normal[i, 1], normal[i, 2]
        if ortho:
            f = nx * e[0] + ny * e[1] + nz * e[2]
        else:
            f = nx * (x - e[0]) + ny * (y - e[1]) + nz * (z - e[2])
        if not f <= 0:
            continue
        if mixed[i] and pview[i] != view:
            continue
        p = int(py) * width + int(px)
        count[p] += 1
        key = d
        if view != NO_VIEW and pview[i] == view:
            key = np.float32(-1.0)
        a = np.int16(age[i])
        if key < zbest[p]:
            zbest[p] = key
            depth_img[p] = d
            abest[p] = a
            point_img[p] = i
        elif key == zbest[p]:
            if d < depth_img[p]:
                depth_img[p] = d
            if a <= abest[p]:
                abest[p] = a
                point_img[p] = i


@jit.kernel
def _merge_zbuffers_kernel(point_img, depth_img, count, zbest, abest, point2, depth2, count2, zbest2, abest2):
    """Merge the second z-buffer (``*2``) into the first: the smaller key wins, then the younger
    point, then the later slot; the depth is the smallest among the winning key's points. (Each
    buffer saw its slots in increasing order, so within one the later slot won already.)"""
    for q in range(point_img.shape[0]):
        count[q] += count2[q]
        if point2[q] < 0:
            continue
        if point_img[q] < 0 or zbest2[q] < zbest[q]:
            point_img[q], depth_img[q], zbest[q], abest[q] = point2[q], depth2[q], zbest2[q], abest2[q]
        elif zbest2[q] == zbest[q]:
            depth_img[q] = min(depth_img[q], depth2[q])
            if abest2[q] < abest[q] or (abest2[q] == abest[q] and point2[q] > point_img[q]):
                point_img[q], abest[q] = point2[q], abest2[q]


@jit.kernel
def _cull_kernel(point2, depth2, age, pview, normal, view, factor, test_edges, region, before, culled, ask,
                 isolated, y0, y1, nrm, fresh_d, fresh, cd, cc, cn, m0):
    """Depth culling against the 3x3 average and fresh points' 5x5 minimum; ``ask``: the pixels
    whose 3x3 normals disagree, with fewer than ``isolated`` points in their 3x3, or in ``region``
    and older than ``before``, for the ray test.

    Rows ``y0`` to ``y1`` of ``culled`` and ``ask``; the per-pixel passes before run over two more
    rows each side (the neighbourhoods need them), into the shared scratch images ``nrm`` ...
    ``m0``: bands run side by side (two threads taking them in turns), and where their margins
    overlap they write equal values.
    """
    H, W = point2.shape
    zero, one = np.float32(0.0), np.float32(1.0)
    a0, a1 = max(y0 - 2, 0), min(y1 + 2, H)  # the rows the first passes cover
    for y in range(a0, a1):
        for x in range(W):
            s = point2[y, x]
            if s >= 0:
                nrm[y, x, 0], nrm[y, x, 1], nrm[y, x, 2] = normal[s, 0], normal[s, 1], normal[s, 2]
                f = age[s] == 0 or (view != NO_VIEW and pview[s] == view)
                fresh[y, x] = f
                fresh_d[y, x] = depth2[y, x] if f else np.float32(np.inf)
            else:
                nrm[y, x, 0], nrm[y, x, 1], nrm[y, x, 2] = zero, zero, zero
                fresh[y, x] = False
                fresh_d[y, x] = np.float32(np.inf)
    # the 5x5 minimum of fresh depths (two 3x3 minimums in the numpy form): rows here, columns below
    for y in range(a0, a1):
        for x in range(W):
            v = fresh_d[y, x]
            for xx in range(max(x - 2, 0), min(x + 3, W)):
                v = min(v, fresh_d[y, xx])
            m0[y, x] = v
    # 3x3 sums of depth, count and normal, in the numpy form's order of additions (y, then x)
    b0, b1 = max(y0 - 1, 0), min(y1 + 1, H)
    for y in range(b0, b1):
        for x in range(W):
            h = point2[y, x] >= 0
            d = depth2[y, x] if h else zero
            c = one if h else zero
            n0, n1, n2 = nrm[y, x, 0], nrm[y, x, 1], nrm[y, x, 2]
            if y > 0:
                h = point2[y - 1, x] >= 0
                d += depth2[y - 1, x] if h else zero
                c += one if h else zero
                n0 += nrm[y - 1, x, 0]
                n1 += nrm[y - 1, x, 1]
                n2 += nrm[y - 1, x, 2]
            if y < H - 1:
                h = point2[y + 1, x] >= 0
                d += depth2[y + 1, x] if h else zero
                c += one if h else zero
                n0 += nrm[y + 1, x, 0]
                n1 += nrm[y + 1, x, 1]
                n2 += nrm[y + 1, x, 2]
            cd[y, x], cc[y, x] = d, c
            cn[y, x, 0], cn[y, x, 1], cn[y, x, 2] = n0, n1, n2
    for y in range(y0, y1):
        for x in range(W):
            if point2[y, x] < 0 or fresh[y, x]:
                continue
            m1 = m0[y, x]
            for yy in range(max(y - 2, 0), min(y + 3, H)):
                m1 = min(m1, m0[yy, x])
            dsum, dcnt = cd[y, x], cc[y, x]
            s0, s1, s2 = cn[y, x, 0], cn[y, x, 1], cn[y, x, 2]
            if x > 0:
                dsum += cd[y, x - 1]
                dcnt += cc[y, x - 1]
                s0 += cn[y, x - 1, 0]
                s1 += cn[y, x - 1, 1]
                s2 += cn[y, x - 1, 2]
            if x < W - 1:
                dsum += cd[y, x + 1]
                dcnt += cc[y, x + 1]
                s0 += cn[y, x + 1, 0]
                s1 += cn[y, x + 1, 1]
                s2 += cn[y, x + 1, 2]
            avg = dsum / max(dcnt, one)
            d = depth2[y, x]
            behind = d > avg * factor
            n0, n1, n2 = nrm[y, x, 0], nrm[y, x, 1], nrm[y, x, 2]
            if n0 == 0 and n1 == 0 and n2 == 0:  # a background point: behind most of its neighbours
                nearer = 0
                for yy in range(max(y - 1, 0), min(y + 2, H)):
                    for xx in range(max(x - 1, 0), min(x + 2, W)):
                        if (yy != y or xx != x) and point2[yy, xx] >= 0 and depth2[yy, xx] * factor < d:
                            nearer += 1
                behind = 2 * nearer > dcnt - 1
            if (behind and dcnt >= 3) or d > m1 * factor:
                culled[y, x] = True
                continue
            if not test_edges:
                continue
            agree = (s0 * n0 + s1 * n1 + s2 * n2) / max(dcnt, one)
            doubt = (agree < np.float32(0.9) or dcnt < isolated
                     or (region[y, x] and pview[point2[y, x]] < before))
            if doubt and n0 * n0 + n1 * n1 + n2 * n2 > 0:
                ask[y, x] = True


@jit.kernel
def _frame_kernel(point2, depth2, culled, radiance, age, weight, color, age_img, weight_img, max_age, y0, y1):
    """The frame's rows ``y0`` to ``y1``: culled pixels emptied, the winners' colour, age and W."""
    W = point2.shape[1]
    for y in range(y0, y1):
        for x in range(W):
            s = point2[y, x]
            if s >= 0 and culled[y, x]:
                point2[y, x] = -1
                depth2[y, x] = np.inf
                s = -1
            if s >= 0:
                color[y, x, 0], color[y, x, 1], color[y, x, 2] = radiance[s, 0], radiance[s, 1], radiance[s, 2]
                age_img[y, x] = age[s]
                weight_img[y, x] = weight[s]
            else:
                age_img[y, x] = max_age


def _reproject_compiled(points, camera, depth_tolerance, view, occluded, suspect):
    H, W = camera.height, camera.width
    npx = H * W
    depth_img = np.full(npx, np.inf, np.float32)
    point_img = np.full(npx, -1, np.int64)
    count = np.zeros(npx, np.int32)
    vid = NO_VIEW if view is None else int(view)
    if points.alive.any():
        m = (camera.projection_matrix @ camera.view_matrix).astype(np.float32)
        vz = camera.view_matrix[2].astype(np.float32)
        cam_to_world = inverse4(camera.view_matrix)
        if camera.is_ortho:
            e = (-cam_to_world[:3, 2]).astype(np.float32)
        else:
            e = cam_to_world[:3, 3].astype(np.float32)
        near = np.float32(0.0 if camera.is_ortho else 1e-6)
        args = (points.position, points.normal, points.alive, points.mixed, points.view, points.age, m, vz, e,
                bool(camera.is_ortho), np.float32(0.5 * W), np.float32(0.5 * H), near, vid)
        # the slots in CHUNKS runs, taken in turns by two threads, each into its own z-buffer;
        # then the two are merged (same result)
        zbest = np.full(npx, np.inf, np.float32)
        abest = np.zeros(npx, np.int16)
        second = (np.full(npx, -1, np.int64), np.full(npx, np.inf, np.float32), np.zeros(npx, np.int32),
                  np.full(npx, np.inf, np.float32), np.zeros(npx, np.int16))
        buffers = ((point_img, depth_img, count, zbest, abest), second)
        cap = points.capacity
        jit.in_turns(lambda k, t: _zbuffer_kernel(*args, *buffers[t], W, H, k * cap // CHUNKS, (k + 1) * cap // CHUNKS),
                     CHUNKS)
        _merge_zbuffers_kernel(point_img, depth_img, count, zbest, abest, *second)
    point2 = point_img.reshape(H, W)
    depth2 = depth_img.reshape(H, W)
    culled = np.zeros((H, W), bool)
    ask = np.zeros((H, W), bool)
    if suspect is not None and occluded is not None:
        region, before = np.ascontiguousarray(suspect[0], bool), int(suspect[1])
    else:
        region, before = np.zeros((1, 1), bool), 0
    if region.shape != (H, W):
        region = np.zeros((H, W), bool)
    scratch = (np.empty((H, W, 3), np.float32), np.empty((H, W), np.float32), np.empty((H, W), np.bool_),
               np.empty((H, W), np.float32), np.empty((H, W), np.float32), np.empty((H, W, 3), np.float32),
               np.empty((H, W), np.float32))
    args = (point2, depth2, points.age, points.view, points.normal, vid, np.float32(1.0 + depth_tolerance),
            occluded is not None, region, before, culled, ask, np.float32(ISOLATED))
    bands = min(CHUNKS, max(H // 8, 1))  # bands of rows, taken in turns by two threads
    jit.in_turns(lambda k, t: _cull_kernel(*args, k * H // bands, (k + 1) * H // bands, *scratch), bands)
    if occluded is not None and ask.any():
        slots = point2[ask]
        culled[ask] = occluded(camera, points.position[slots], points.normal[slots])
    color = np.zeros((H, W, 3), np.float32)
    age = np.empty((H, W), np.uint8)
    weight = np.zeros((H, W), np.float32)
    fargs = (point2, depth2, culled, points.radiance, points.age, points.weight, color, age, weight, np.uint8(MAX_AGE))
    jit.in_turns(lambda k, t: _frame_kernel(*fargs, k * H // bands, (k + 1) * H // bands), bands)
    return Frame(color, depth2, point2, age, weight, count.reshape(H, W))



FILL_3X3 = ((1, 2, 1), (2, 4, 2), (1, 2, 1))


def _gather(weighted, hasf, ys, xs, radius, weights=None):
    """Weighted colour sum and weight of each pixel (ys, xs)'s neighbourhood (zero outside the image)."""
    H, W = hasf.shape
    Wp = W + 2 * radius
    cp = np.pad(weighted, ((radius, radius), (radius, radius), (0, 0))).reshape(-1, 3)
    hp = np.pad(hasf, radius).ravel()
    at = (ys + radius) * Wp + (xs + radius)  # flat indices into the padded image
    num = np.zeros((len(ys), 3), np.float32)
    den = np.zeros(len(ys), np.float32)
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            w = 1.0 if weights is None else weights[dy + 1][dx + 1]
            k = at + (dy * Wp + dx)
            if w == 1.0:
                num += np.take(cp, k, axis=0)
                den += np.take(hp, k)
            else:
                num += np.float32(w) * np.take(cp, k, axis=0)
                den += np.float32(w) * np.take(hp, k)
    return num, den


def fill_holes(frame):
    """Fill pixels without a point from their neighbours (3x3 weighted, 7x7 prefilter where sparse).

    Each filter runs as a gather over the pixels that need it when they are few (a sixth of a
    jittered point set's pixels end up empty after a small camera move), over the whole image
    when they are many.
    """
    has = ~frame.empty
    hole = ~has
    n_holes = int(hole.sum())
    if n_holes == 0 or n_holes == hole.size:  # nothing to fill, or nothing to fill from
        return frame
    if jit.enabled():
        color = frame.color.copy()
        _fill_kernel(color, has)
        frame.color = color
        return frame
    hasf = has.astype(np.float32)
    weighted = frame.color * hasf[..., None]
    color = frame.color.copy()
    if n_holes < hole.size // 8:
        ys, xs = np.nonzero(hole)
        num, den = _gather(weighted, hasf, ys, xs, 1, FILL_3X3)
        ok = den > 0
        color[ys[ok], xs[ok]] = num[ok] / den[ok, None]
        sparse = np.zeros(hole.shape, bool)
        sparse[ys[~ok], xs[~ok]] = True
    else:
        num = _neighbour_sum(weighted, FILL_3X3)
        den = _neighbour_sum(hasf, FILL_3X3)
        near = hole & (den > 0)
        color = np.where(near[..., None], num / np.maximum(den, np.float32(1e-30))[..., None], color)
        sparse = hole & (den == 0)
    n_sparse = int(sparse.sum())
    if n_sparse == 0:
        frame.color = color
        return frame
    # 7x7 box prefilter
    if n_sparse < hole.size // 32:
        sy, sx = np.nonzero(sparse)
        num, den = _gather(weighted, hasf, sy, sx, 3)
        ok = den > 0
        color[sy[ok], sx[ok]] = num[ok] / den[ok, None]
        left = np.zeros(hole.shape, bool)
        left[sy[~ok], sx[~ok]] = True
    else:
        n = _box(_box(weighted, 3, 0), 3, 1)
        d = _box(_box(hasf, 3, 0), 3, 1)
        ok = sparse & (d > 0)
        color[ok] = n[ok] / d[ok, None]
        left = sparse & ~ok
    # still empty (a sparse first picture, a wide disocclusion): grow the filled region 3 pixels a pass
    # (a gather where few are left, else box filters within the bounding box of what is left)
    known = ~left
    H, W = known.shape
    for _ in range(16):
        ys, xs = np.nonzero(~known)
        if len(ys) == 0:
            break
        if len(ys) < known.size // 32:  # few: gather each one's 7x7
            kf = known.astype(np.float32)
            num, den = _gather(color * kf[..., None], kf, ys, xs, 3)
            ok = den > 0
            if not ok.any():
                break
            color[ys[ok], xs[ok]] = num[ok] / den[ok, None]
            known[ys[ok], xs[ok]] = True
            continue
        y0, y1 = max(ys.min() - 3, 0), min(ys.max() + 4, H)
        x0, x1 = max(xs.min() - 3, 0), min(xs.max() + 4, W)
        kw, cw = known[y0:y1, x0:x1], color[y0:y1, x0:x1]
        kf = kw.astype(np.float32)
        n = _box(_box(cw * kf[..., None], 3, 0), 3, 1)
        d = _box(_box(kf, 3, 0), 3, 1)
        ok = ~kw & (d > 0)
        if not ok.any():
            break
        cw[ok] = n[ok] / d[ok, None]
        kw |= ok
    frame.color = color
    return frame


@jit.helper
def _window_sum(color, mask, y, x, radius, tent):
    """Colour sum and weight over the ``mask`` pixels within ``radius`` of (y, x): weights 1, or with
    ``tent`` (2 - |dy|) (2 - |dx|) (``FILL_3X3`` for radius 1)."""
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
