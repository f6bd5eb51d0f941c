"""Reprojection and depth culling (Walter et al. 1999, sections 3-4; 2002): the frame of the render cache.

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
neighbours lie in front of it: a single near neighbour would pull the average below it.
The pixels left without a point are filled by ``holes.fill_holes``.

The passes are kernels (``jit``): one loop over the points (projection and z-buffer, in runs of
slots taken in turns by the threads, each into its own z-buffer, then merged) and loops over the
pixels in bands of rows: the culling, whose first pass also gathers the winners' attributes into the
frame's images, and the emptying of the culled pixels after the ray test. Their numpy definition is
the test oracle ``tests/core/oracles/render_cache.py``.

Besides colour, depth, age, W and change, the frame gives each pixel its point's subpixel position
(``offset``: where in the pixel it projects, for the display filter's reconstruction) and its
relative variance of the mean (``variance``: m2 / (n (n - 1)) / (lum^2 + VARIANCE_FLOOR) from the
points' Welford sums, -1 when unknown (fewer than VARIANCE_MIN_SAMPLES); the priority image raises noisy points).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import jit
from ..camera import inverse4
from .points import MAX_AGE

ISOLATED = 3  # points in its 3x3 (itself included) below which an older point is ray-tested
PIECES_PER_THREAD = 4  # runs of slots / bands of rows per thread (taken in turns, see jit.in_turns)
NO_VIEW = np.iinfo(np.int64).min  # ``view=None`` in the kernels (no point has this view id)
VARIANCE_FLOOR = 0.01  # the squared luminance added to the denominator of ``Frame.variance`` (dark points)
# ``Frame.variance`` is known from this many samples of a point on (fewer: -1). A variance from two or
# three samples of heavy-tailed noise (a rare bright path) is often near 0: the priority would stop
# sampling that point while its mean is still far off (measured on test_edits' hall, 48 still frames at a
# quarter of the pixels: two seeds' images 0.032 apart (mean abs / mean) with a minimum of 2, 0.026 with 8)
VARIANCE_MIN_SAMPLES = 8


@dataclass
class Frame:
    """The reprojected image; pixels without a point have ``point == -1``."""

    color: np.ndarray    # (H, W, 3) float32 (holes filled by ``holes.fill_holes``)
    depth: np.ndarray    # (H, W) float32, inf where empty
    point: np.ndarray    # (H, W) int64 slot of the winning point, -1 where empty
    age: np.ndarray      # (H, W) uint8, MAX_AGE where empty
    weight: np.ndarray   # (H, W) float32 ILV weight W of the point (0 where empty)
    count: np.ndarray    # (H, W) int32 points that projected into the pixel (before z-test)
    change: np.ndarray = None  # (H, W) float32 the point's last relative change (0 where empty; points.py)
    offset: np.ndarray = None  # (H, W, 2) float32 where in its pixel the point projects, [0, 1)^2 (0.5 where empty)
    variance: np.ndarray = None  # (H, W) float32 the point's relative variance of its mean (-1: unknown, empty)
    unfilled: np.ndarray = None  # (H, W) bool holes no compatible point reached (``holes.fill_holes`` sets it)

    @property
    def empty(self):
        return self.point < 0


def reproject(points, camera, depth_tolerance=0.1, view=None, occluded=None, suspect=None, threads=None):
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

    ``threads``: how many threads the passes run on (``RenderSettings.threads``; the machine's
    cores by default). Every slot of the cache is projected, dead or alive (the cache is nearly
    full after a few frames, and gathering the live ones first cost more than projecting the rest).
    """
    threads = jit.machine_threads() if threads is None else max(1, int(threads))
    H, W = camera.height, camera.width
    npx = H * W
    depth_img = np.full(npx, np.inf, np.float32)
    point_img = np.full(npx, -1, np.int64)
    count = np.zeros(npx, np.int32)
    vid = NO_VIEW if view is None else int(view)
    m, half_w, half_h = _projection(camera)
    if points.alive.any():
        vz = camera.view_matrix[2].astype(np.float32)
        cam_to_world = inverse4(camera.view_matrix)
        if camera.is_ortho:
            e = (-cam_to_world[:3, 2]).astype(np.float32)
        else:
            e = cam_to_world[:3, 3].astype(np.float32)
        near = np.float32(0.0 if camera.is_ortho else 1e-6)
        args = (points.position, points.normal, points.alive, points.mixed, points.view, points.age, m, vz, e,
                bool(camera.is_ortho), half_w, half_h, near, vid)
        # runs of slots taken in turns by the threads, each into its own z-buffer (made by the
        # thread on its first run), merged afterwards by ranges of pixels
        runs = PIECES_PER_THREAD * threads
        buffers = [(point_img, depth_img, count, np.full(npx, np.inf, np.float32), np.zeros(npx, np.int16))]
        buffers += [None] * (jit.workers(runs, threads) - 1)
        cap = points.capacity

        def zbuffer(k, t):
            if buffers[t] is None:
                buffers[t] = (np.full(npx, -1, np.int64), np.full(npx, np.inf, np.float32), np.zeros(npx, np.int32),
                              np.full(npx, np.inf, np.float32), np.zeros(npx, np.int16))
            _zbuffer_kernel(*args, *buffers[t], W, H, k * cap // runs, (k + 1) * cap // runs)

        jit.in_turns(zbuffer, runs, threads)
        others = [b for b in buffers[1:] if b is not None]
        if others:
            def merge(k, _t):
                for b in others:
                    _merge_zbuffers_kernel(*buffers[0], *b, k * npx // runs, (k + 1) * npx // runs)

            jit.in_turns(merge, runs, threads)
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
    # the frame's images, written by the culling's gather pass (the winners' attributes) and
    # emptied where culled afterwards
    color = np.empty((H, W, 3), np.float32)
    age = np.empty((H, W), np.uint8)
    weight = np.empty((H, W), np.float32)
    change = np.empty((H, W), np.float32)
    offset = np.empty((H, W, 2), np.float32)
    variance = np.empty((H, W), np.float32)
    m2 = getattr(points, "m2", None)
    has_m2 = m2 is not None
    m2 = m2 if has_m2 else np.zeros(1, np.float32)
    samples = points.samples if has_m2 else np.zeros(1, np.int32)
    scratch = (np.empty((H, W, 3), np.float32), np.empty((H, W), np.float32), np.empty((H, W), np.float32),
               np.empty((H, W), np.float32), np.empty((H, W), np.float32), np.empty((H, W), np.float32),
               np.empty((H, W), np.float32), np.empty((H, W, 3), np.float32))
    args = (point2, depth2, points.age, points.view, points.normal, vid, np.float32(1.0 + depth_tolerance),
            occluded is not None, region, before, culled, ask, np.float32(ISOLATED),
            points.position, points.radiance, points.weight, points.change, m2, samples, has_m2, m, half_w, half_h,
            color, age, weight, change, offset, variance)
    bands = min(PIECES_PER_THREAD * threads, max(H // 8, 1))  # bands of rows (at least 8), taken in turns
    jit.in_turns(lambda k, t: _cull_kernel(*args, k * H // bands, (k + 1) * H // bands, *scratch), bands, threads)
    if occluded is not None and ask.any():
        slots = point2[ask]
        culled[ask] = occluded(camera, points.position[slots], points.normal[slots])
    fargs = (point2, depth2, culled, color, age, weight, change, offset, variance, np.uint8(MAX_AGE))
    jit.in_turns(lambda k, t: _empty_culled_kernel(*fargs, k * H // bands, (k + 1) * H // bands), bands, threads)
    return Frame(color, depth2, point2, age, weight, count.reshape(H, W), change, offset, variance)


def _projection(camera):
    """The fused 4x4 (float32) and the half image size that ``_project_point`` takes (``camera.project``)."""
    m = (camera.projection_matrix @ camera.view_matrix).astype(np.float32)
    return m, np.float32(0.5 * camera.width), np.float32(0.5 * camera.height)


@jit.helper
def _project_point(x, y, z, m, half_w, half_h):
    """Continuous pixel coordinates (px, py) of a world point, as ``camera.project`` computes them."""
    one = np.float32(1.0)
    cx = x * m[0, 0] + y * m[0, 1] + z * m[0, 2] + m[0, 3]
    cy = x * m[1, 0] + y * m[1, 1] + z * m[1, 2] + m[1, 3]
    w = x * m[3, 0] + y * m[3, 1] + z * m[3, 2] + m[3, 3]
    if not abs(w) > np.float32(1e-12):
        w = np.float32(1e-12)
    return (cx / w + one) * half_w, (one - cy / w) * half_h


@jit.kernel
def _zbuffer_kernel(position, normal, alive, mixed, pview, age, m, vz, e, ortho, half_w, half_h, near,
                    view, point_img, depth_img, count, zbest, abest, width, height, lo, hi):
    """Project and z-buffer slots ``lo`` to ``hi``: live points in front of the camera, inside the
    image, facing it (n . (p - eye) <= 0, n . view direction for orthographic cameras) and not mixed
    unless computed for ``view``. The key is the depth, or -1 for a point of the current view (it was
    hit by its own pixel's ray: it wins that pixel); among a pixel's points with the smallest key the
    youngest wins (the last slot of those), and the pixel's depth is the smallest depth among that
    key's points. ``zbest`` and ``abest`` receive each pixel's key and age."""
    for i in range(lo, hi):
        if not alive[i]:
            continue
        x, y, z = position[i, 0], position[i, 1], position[i, 2]
        px, py = _project_point(x, y, z, m, half_w, half_h)
        d = -(x * vz[0] + y * vz[1] + z * vz[2] + vz[3])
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
def _merge_zbuffers_kernel(point_img, depth_img, count, zbest, abest, point2, depth2, count2, zbest2, abest2, lo, hi):
    """Merge pixels ``lo`` to ``hi`` of a second z-buffer (``*2``) into the first: the smaller key
    wins, then the younger point, then the later slot; the depth is the smallest among the winning
    key's points. (Each buffer saw its slots in increasing order, so within one the later slot won
    already; the rule is the same in any order of merging.)"""
    for q in range(lo, hi):
        count[q] += count2[q]
        if point2[q] < 0:
            continue
        if point_img[q] < 0 or zbest2[q] < zbest[q]:
            point_img[q], depth_img[q], zbest[q], abest[q] = point2[q], depth2[q], zbest2[q], abest2[q]
        elif zbest2[q] == zbest[q]:
            depth_img[q] = min(depth_img[q], depth2[q])
            if abest2[q] < abest[q] or (abest2[q] == abest[q] and point2[q] > point_img[q]):
                point_img[q], abest[q] = point2[q], abest2[q]


@jit.helper
def _sum3(src, dst, n, step):
    """dst[j] = src[j] + src[j - step] + src[j + step] over flat rows of ``n`` values (terms outside
    left out; the oracle's order: centre, before, after): loops the compiler vectorizes."""
    for j in range(n):
        dst[j] = src[j]
    for j in range(step, n):
        dst[j] += src[j - step]
    for j in range(n - step):
        dst[j] += src[j + step]


@jit.helper
def _min5(src, dst, n):
    """dst[j] = the minimum of src[j - 2 .. j + 2] (terms outside left out)."""
    for j in range(n):
        dst[j] = src[j]
    for k in range(1, 3):
        for j in range(k, n):
            dst[j] = min(dst[j], src[j - k])
        for j in range(n - k):
            dst[j] = min(dst[j], src[j + k])


@jit.helper
def _column3(src, dst, tmp, y, H):
    """Row ``y`` of ``dst`` (H, n): the column sums of rows y, y - 1, y + 1 of ``src`` in that order,
    made in ``tmp`` (this band's own row) and then copied: bands whose margins overlap write the same
    rows of ``dst``, each value once and final (a sum built in place would be read half made)."""
    n = src.shape[1]
    for j in range(n):
        tmp[j] = src[y, j]
    if y > 0:
        for j in range(n):
            tmp[j] += src[y - 1, j]
    if y < H - 1:
        for j in range(n):
            tmp[j] += src[y + 1, j]
    for j in range(n):
        dst[y, j] = tmp[j]


@jit.kernel
def _cull_kernel(point2, depth2, age, pview, normal, view, factor, test_edges, region, before, culled, ask,
                 isolated, position, radiance, weight, change, m2, samples, has_m2, m, half_w, half_h,
                 color, age_img, weight_img, change_img, offset, variance, y0, y1, nrm, dm, hc, fresh_d, m0, cd, cc,
                 cn):
    """Depth culling against the 3x3 average and fresh points' 5x5 minimum; ``ask``: the pixels
    whose 3x3 normals disagree, with fewer than ``isolated`` points in their 3x3, or in ``region``
    and older than ``before``, for the ray test. The first pass also writes rows ``y0`` to ``y1``
    of the frame's images: the winners' colour, age, W, change, subpixel offset and variance.

    Rows ``y0`` to ``y1`` of ``culled`` and ``ask``; the per-pixel passes before run over two more
    rows each side (the neighbourhoods need them), into the shared scratch images ``nrm`` ...
    ``cn``: bands run side by side (threads taking them in turns), and where their margins
    overlap they write equal values. The neighbourhood sums and minima run over whole rows
    (``_column3``, ``_sum3``, ``_min5``: loops without branches) in the oracle's order.
    """
    H, W = point2.shape
    zero, one, inf = np.float32(0.0), np.float32(1.0), np.float32(np.inf)
    a0, a1 = max(y0 - 2, 0), min(y1 + 2, H)  # the rows the first passes cover
    row_min = np.empty(W, np.float32)
    for y in range(a0, a1):
        frame_row = y0 <= y < y1
        for x in range(W):
            s = point2[y, x]
            if s >= 0:
                d = depth2[y, x]
                nrm[y, x, 0], nrm[y, x, 1], nrm[y, x, 2] = normal[s, 0], normal[s, 1], normal[s, 2]
                f = age[s] == 0 or (view != NO_VIEW and pview[s] == view)
                fresh_d[y, x] = d if f else inf
                dm[y, x], hc[y, x] = d, one
                if frame_row:
                    r, g, b = radiance[s, 0], radiance[s, 1], radiance[s, 2]
                    color[y, x, 0], color[y, x, 1], color[y, x, 2] = r, g, b
                    age_img[y, x] = age[s]
                    weight_img[y, x] = weight[s]
                    change_img[y, x] = change[s]
                    px, py = _project_point(position[s, 0], position[s, 1], position[s, 2], m, half_w, half_h)
                    offset[y, x, 0], offset[y, x, 1] = px - np.floor(px), py - np.floor(py)
                    v = np.float32(-1.0)
                    if has_m2 and samples[s] >= VARIANCE_MIN_SAMPLES:
                        n = np.float64(samples[s])
                        lum = r * np.float32(0.2126) + g * np.float32(0.7152) + b * np.float32(0.0722)
                        v = np.float32(np.float64(m2[s]) / (n * (n - 1.0)) / (np.float64(lum) ** 2 + VARIANCE_FLOOR))
                    variance[y, x] = v
            else:
                nrm[y, x, 0], nrm[y, x, 1], nrm[y, x, 2] = zero, zero, zero
                fresh_d[y, x] = inf
                dm[y, x], hc[y, x] = zero, zero
                if frame_row:
                    color[y, x, 0], color[y, x, 1], color[y, x, 2] = zero, zero, zero
                    age_img[y, x] = MAX_AGE
                    weight_img[y, x], change_img[y, x] = zero, zero
                    offset[y, x, 0], offset[y, x, 1] = np.float32(0.5), np.float32(0.5)
                    variance[y, x] = np.float32(-1.0)
        # the 5x5 minimum of fresh depths (a 5-wide minimum of a 5-tall one): rows here, columns below
        # (into this band's row, then copied: see ``_column3``)
        _min5(fresh_d[y], row_min, W)
        for x in range(W):
            m0[y, x] = row_min[x]
    # 3x3 sums of depth, count and normal: columns here, rows below
    nrm3, cn3 = nrm.reshape((H, 3 * W)), cn.reshape((H, 3 * W))
    tmp = np.empty(3 * W, np.float32)
    for y in range(max(y0 - 1, 0), min(y1 + 1, H)):
        _column3(dm, cd, tmp, y, H)
        _column3(hc, cc, tmp, y, H)
        _column3(nrm3, cn3, tmp, y, H)
    m1r, dsr, dcr, snr = np.empty(W, np.float32), np.empty(W, np.float32), np.empty(W, np.float32), \
        np.empty(3 * W, np.float32)
    for y in range(y0, y1):
        for x in range(W):
            m1r[x] = m0[y, x]
        for yy in range(max(y - 2, 0), min(y + 3, H)):
            for x in range(W):
                m1r[x] = min(m1r[x], m0[yy, x])
        _sum3(cd[y], dsr, W, 1)
        _sum3(cc[y], dcr, W, 1)
        _sum3(cn3[y], snr, 3 * W, 3)
        for x in range(W):
            if point2[y, x] < 0 or fresh_d[y, x] < inf:
                continue
            dsum, dcnt = dsr[x], dcr[x]
            s0, s1, s2 = snr[3 * x], snr[3 * x + 1], snr[3 * x + 2]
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
            if (behind and dcnt >= 3) or d > m1r[x] * factor:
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
def _empty_culled_kernel(point2, depth2, culled, color, age, weight, change, offset, variance, max_age, y0, y1):
    """Rows ``y0`` to ``y1`` of the frame: the culled pixels emptied (as pixels no point reached)."""
    W = point2.shape[1]
    zero = np.float32(0.0)
    for y in range(y0, y1):
        for x in range(W):
            if culled[y, x]:
                point2[y, x] = -1
                depth2[y, x] = np.inf
                color[y, x, 0], color[y, x, 1], color[y, x, 2] = zero, zero, zero
                age[y, x] = max_age
                weight[y, x], change[y, x] = zero, zero
                offset[y, x, 0], offset[y, x, 1] = np.float32(0.5), np.float32(0.5)
                variance[y, x] = np.float32(-1.0)
