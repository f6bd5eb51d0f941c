"""The priority image and the choice of pixels to recompute (Walter et al. 1999, section 5; paper 4.1, 4.4).

Priority of a pixel, in [0, 1]:

* its point's age / 255 (older points are more likely wrong),
* raised where few points reprojected into its 3x3 neighbourhood (density):
  a pixel without a point gets its neighbourhood's emptiness (1 in an empty region) or
  its neighbours' mean priority, whichever is higher (1 while the camera stays still),
* divided by the ILV weight W its point was shaded with (section 4.4: a low W means
  the indirect light was interpolated from few or distant records); W = 0 gives the
  maximum priority,
* plus ``priority_change`` times the point's last relative change (``points.relative_change``,
  clipped to [0, 1]: where shading moves from frame to frame, a point is likely wrong again;
  ``RenderSettings.priority_change``, 0: off),
* at least ``priority_edges`` on an edge (``RenderSettings.priority_edges``, 0: off): a pixel whose
  3x3 holds a point more than EDGE_DEPTH farther or nearer (relative), of a normal at a cosine
  below EDGE_COS or on another object (the silhouettes, creases and contacts where reprojected
  points go wrong first and the ILV interpolation leaks).

The requested number of samples is then chosen by Floyd-Steinberg error diffusion
of the priority image scaled to that total (``dither.error_diffusion``), so samples
spread out in proportion to priority with no clumps.

The priority image is one kernel (``jit``); its numpy definition is the test oracle
``tests/core/oracles/render_cache.py``.
"""
from __future__ import annotations

import numpy as np

from .. import jit
from .points import MAX_AGE

EDGE_DEPTH = 0.05  # |d_q - d_p| > EDGE_DEPTH * min(d_p, d_q): a depth edge
EDGE_COS = 0.9     # n_p . n_q < EDGE_COS (both points with a normal): a crease


def priority_image(frame, use_weight=True, still=False, edges=0.0, change=0.0, points=None):
    """The priority (H, W) float32 in [0, 1] of every pixel of ``frame`` (the rules above).

    A pixel without a point gets its 3x3's emptiness, or the mean priority of the points around it
    (which the hole filling reads it from), whichever is higher. A hole amid points (a sixth of
    the pixels after a small camera move, where the reprojected points fall between pixel
    centres) is filled well from them; a pixel in an empty region (a disocclusion) gets 1. When
    every hole had 1, those scattered holes took most of a frame's samples from the disoccluded
    regions, which then stayed empty for many frames. ``still`` (the camera has not moved since
    the last frame): a hole is a pixel this view has not sampled yet, and gets 1 too, so that
    refinement reaches every pixel. ``use_weight``: divide by W (the ILV method).

    ``change`` (> 0, with ``frame.change``) adds that times each point's change; ``edges`` (> 0)
    raises edge pixels to it, from the frame's depth and, given the frame's ``points`` (the
    PointCache its slots index), their normals and object ids too (without: depth edges only).
    """
    out = np.empty(frame.point.shape, np.float32)
    change = float(change) if frame.change is not None else 0.0
    edges = float(edges)
    with_points = edges > 0 and points is not None
    none = np.zeros((1, 1), np.float32)  # an image the kernel does not read
    change_img = np.ascontiguousarray(frame.change, np.float32) if change > 0 else none
    depth_img = np.ascontiguousarray(frame.depth, np.float32) if edges > 0 else none
    normal = points.normal if with_points else np.zeros((1, 3), np.float32)
    obj = points.object if with_points else np.zeros(1, np.int32)
    _priority_kernel(np.ascontiguousarray(frame.point), np.ascontiguousarray(frame.age),
                     np.ascontiguousarray(frame.weight), bool(use_weight), bool(still), np.float32(MAX_AGE),
                     np.float32(max(change, 0.0)), change_img, np.float32(max(edges, 0.0)), depth_img, with_points,
                     normal, obj, out)
    return out


@jit.helper
def _column_sum(p, point, y, x, H):
    """The priorities of the points among (y - 1, x), (y, x), (y + 1, x), added centre first."""
    t = p[y, x] if point[y, x] >= 0 else np.float32(0.0)
    if y > 0 and point[y - 1, x] >= 0:
        t += p[y - 1, x]
    if y < H - 1 and point[y + 1, x] >= 0:
        t += p[y + 1, x]
    return t


@jit.helper
def _on_edge(point, depth, with_points, normal, obj, y, x, H, W):
    """Whether the point at (y, x) has a point in its 3x3 across a depth, normal or object edge."""
    s = point[y, x]
    d = depth[y, x]
    tol = np.float32(EDGE_DEPTH)
    for yy in range(max(y - 1, 0), min(y + 2, H)):
        for xx in range(max(x - 1, 0), min(x + 2, W)):
            t = point[yy, xx]
            if t < 0 or (yy == y and xx == x):
                continue
            e = depth[yy, xx]
            if abs(e - d) > tol * min(d, e):
                return True
            if with_points:
                if obj[s] >= 0 and obj[t] >= 0 and obj[s] != obj[t]:
                    return True
                a0, a1, a2 = normal[s, 0], normal[s, 1], normal[s, 2]
                b0, b1, b2 = normal[t, 0], normal[t, 1], normal[t, 2]
                if ((a0 != 0 or a1 != 0 or a2 != 0) and (b0 != 0 or b1 != 0 or b2 != 0)
                        and a0 * b0 + a1 * b1 + a2 * b2 < np.float32(EDGE_COS)):
                    return True
    return False


@jit.kernel
def _priority_kernel(point, age, weight, use_weight, still, max_age, change_w, change, edges, depth, with_points,
                     normal, obj, out):
    """``priority_image`` as three passes over the pixels (3x3 sums: the column's three, then the row's)."""
    H, W = point.shape
    one = np.float32(1.0)
    col = np.zeros((H, W), np.float32)   # points in the 3 pixels of each column
    p = np.zeros((H, W), np.float32)
    dens = np.zeros((H, W), np.float32)
    cnt = np.zeros((H, W), np.float32)
    for y in range(H):
        for x in range(W):
            c = one if point[y, x] >= 0 else np.float32(0.0)
            if y > 0 and point[y - 1, x] >= 0:
                c += one
            if y < H - 1 and point[y + 1, x] >= 0:
                c += one
            col[y, x] = c
    for y in range(H):
        ins_y = np.float32(1 + (y > 0) + (y < H - 1))
        for x in range(W):
            c = col[y, x]
            if x > 0:
                c += col[y, x - 1]
            if x < W - 1:
                c += col[y, x + 1]
            cnt[y, x] = c
            d = c / (ins_y * np.float32(1 + (x > 0) + (x < W - 1)))
            dens[y, x] = d
            v = max(np.float32(age[y, x]) / max_age, one - d)
            if use_weight:
                w = weight[y, x]
                v = v / max(w, np.float32(1e-6)) if w > 0 else one
            p[y, x] = v
    # the mitigations (issue 16), a pass of their own: the loop above stays as fast without them
    if change_w > 0 or edges > 0:
        for y in range(H):
            for x in range(W):
                if point[y, x] < 0:
                    continue
                v = p[y, x]
                if change_w > 0:
                    v = v + change_w * min(max(change[y, x], np.float32(0.0)), one)
                if edges > 0 and _on_edge(point, depth, with_points, normal, obj, y, x, H, W):
                    v = max(v, edges)
                p[y, x] = v
    # the holes: their 3x3's emptiness, or the mean priority of their neighbours' points
    for y in range(H):
        for x in range(W):
            if point[y, x] >= 0:
                v = p[y, x]
            elif still:
                v = one
            else:
                s = _column_sum(p, point, y, x, H)
                if x > 0:
                    s += _column_sum(p, point, y, x - 1, H)
                if x < W - 1:
                    s += _column_sum(p, point, y, x + 1, H)
                v = max(one - dens[y, x], s / max(cnt[y, x], one))
            out[y, x] = min(max(v, np.float32(0.0)), one)


def choose_samples(priority, count, rng=None):
    """Pixel indices (flat) of ``count`` samples distributed by error diffusion of ``priority``."""
    from .dither import error_diffusion  # noqa: PLC0415

    H, W = priority.shape
    count = int(min(max(count, 0), H * W))
    if count == 0:
        return np.zeros(0, np.int64)
    p = priority.astype(np.float64)
    total = p.sum()
    if total <= 0:
        p = np.ones_like(p)
        total = p.sum()
    # scale to the requested total; values above 1 saturate, so rescale the rest until it adds up
    scale = count / total
    for _ in range(8):
        s = np.minimum(p * scale, 1.0)
        got = s.sum()
        if got >= count * 0.999 or got >= (p > 0).sum():
            break
        scale *= count / max(got, 1e-12)
    chosen = error_diffusion(np.minimum(p * scale, 1.0))
    idx = np.nonzero(chosen.ravel())[0]
    flat = p.ravel()
    # error diffusion loses the error pushed past the image border, so the count is off by a few
    # per cent at low densities: add (or drop) samples at random in proportion to priority
    rng = rng if rng is not None else np.random.default_rng(0)
    if len(idx) > count:
        idx = rng.choice(idx, count, replace=False)
    elif len(idx) < count:
        free = np.ones(H * W, bool)
        free[idx] = False
        rest = np.flatnonzero(free)  # the pixels not chosen, in order (as setdiff1d gave them)
        w = flat[rest] + 1e-12
        idx = np.concatenate([idx, _draw_without_replacement(rest, w, count - len(idx), rng)])
    return np.sort(idx)


def _draw_without_replacement(items, weights, k, rng):
    """``k`` of ``items`` drawn one after another in proportion to ``weights`` (each at most once):
    batches of draws with replacement from one cumulative sum, keeping each item's first draw that
    is not taken yet (the same distribution as ``rng.choice(items, k, replace=False, p=...)``,
    without its checks and normalisation over every item: a few per cent of a frame's samples
    are topped up this way)."""
    if 2 * k > len(items):
        return rng.choice(items, k, replace=False, p=weights / weights.sum())
    cdf = np.cumsum(weights)
    taken = np.zeros(len(items), bool)
    out = []
    need = k
    while need > 0:
        j = np.minimum(np.searchsorted(cdf, rng.random(2 * need + 8) * cdf[-1], side="right"), len(items) - 1)
        j = j[~taken[j]]
        _, first = np.unique(j, return_index=True)
        j = j[np.sort(first)][:need]
        taken[j] = True
        out.append(j)
        need -= len(j)
    return items[np.concatenate(out)]
