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
pixels (culling, the frame's images, in bands of rows). Their numpy definition is the test oracle
``tests/core/oracles/render_cache.py``.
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
    scratch = (np.empty((H, W, 3), np.float32), np.empty((H, W), np.float32), np.empty((H, W), np.bool_),
               np.empty((H, W), np.float32), np.empty((H, W), np.float32), np.empty((H, W, 3), np.float32),
               np.empty((H, W), np.float32))
    args = (point2, depth2, points.age, points.view, points.normal, vid, np.float32(1.0 + depth_tolerance),
            occluded is not None, region, before, culled, ask, np.float32(ISOLATED))
    bands = min(PIECES_PER_THREAD * threads, max(H // 8, 1))  # bands of rows (at least 8), taken in turns
    jit.in_turns(lambda k, t: _cull_kernel(*args, k * H // bands, (k + 1) * H // bands, *scratch), bands, threads)
    if occluded is not None and ask.any():
        slots = point2[ask]
        culled[ask] = occluded(camera, points.position[slots], points.normal[slots])
    color = np.zeros((H, W, 3), np.float32)
    age = np.empty((H, W), np.uint8)
    weight = np.zeros((H, W), np.float32)
    change = np.zeros((H, W), np.float32)
    fargs = (point2, depth2, culled, points.radiance, points.age, points.weight, points.change, color, age, weight,
             change, np.uint8(MAX_AGE))
    jit.in_turns(lambda k, t: _frame_kernel(*fargs, k * H // bands, (k + 1) * H // bands), bands, threads)
    return Frame(color, depth2, point2, age, weight, count.reshape(H, W), change)


@jit.kernel
def _zbuffer_kernel(position, normal, alive, mixed, pview, age, m, vz, e, ortho, half_w, half_h, near,
                    view, point_img, depth_img, count, zbest, abest, width, height, lo, hi):
    """Project and z-buffer slots ``lo`` to ``hi``: live points in front of the camera, inside the
    image, facing it (n . (p - eye) <= 0, n . view direction for orthographic cameras) and not mixed
    unless computed for ``view``. The key is the depth, or -1 for a point of the current view (it was
    hit by its own pixel's ray: it wins that pixel); among a pixel's points with the smallest key the
    youngest wins (the last slot of those), and the pixel's depth is the smallest depth among that
    key's points. ``zbest`` and ``abest`` receive each pixel's key and age."""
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


@jit.kernel
def _cull_kernel(point2, depth2, age, pview, normal, view, factor, test_edges, region, before, culled, ask,
                 isolated, y0, y1, nrm, fresh_d, fresh, cd, cc, cn, m0):
    """Depth culling against the 3x3 average and fresh points' 5x5 minimum; ``ask``: the pixels
    whose 3x3 normals disagree, with fewer than ``isolated`` points in their 3x3, or in ``region``
    and older than ``before``, for the ray test.

    Rows ``y0`` to ``y1`` of ``culled`` and ``ask``; the per-pixel passes before run over two more
    rows each side (the neighbourhoods need them), into the shared scratch images ``nrm`` ...
    ``m0``: bands run side by side (threads taking them in turns), and where their margins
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
    # the 5x5 minimum of fresh depths (a 3x3 minimum of a 3x3 minimum): rows here, columns below
    for y in range(a0, a1):
        for x in range(W):
            v = fresh_d[y, x]
            for xx in range(max(x - 2, 0), min(x + 3, W)):
                v = min(v, fresh_d[y, xx])
            m0[y, x] = v
    # 3x3 sums of depth, count and normal: columns here (y), rows below (x)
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
def _frame_kernel(point2, depth2, culled, radiance, age, weight, change, color, age_img, weight_img, change_img,
                  max_age, y0, y1):
    """The frame's rows ``y0`` to ``y1``: culled pixels emptied, the winners' colour, age, W and change."""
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
                change_img[y, x] = change[s]
            else:
                age_img[y, x] = max_age

