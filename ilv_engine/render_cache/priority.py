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
* at least min(1, sqrt(variance) / VARIANCE_ERROR) where the point's mean has a known relative
  variance (``Frame.variance``, from the samples averaged into it, points.py): its relative standard
  error; a mean VARIANCE_ERROR (10 %) off is as likely wrong as the oldest point (1), so noisy
  accumulated points are sampled again before converged ones. Unknown variance (fewer than
  ``reproject.VARIANCE_MIN_SAMPLES`` samples, -1) adds nothing to a moving view (age and density rule there) and gives UNKNOWN_STILL in
  a still one (a point of few samples is among the least converged, else the variance term starves
  it; below a hole's 1, so a still view's holes still come first),
* at least ``priority_edges`` on an edge (``RenderSettings.priority_edges``, 0: off): a pixel whose
  3x3 holds a point more than EDGE_DEPTH farther or nearer (relative), of a normal at a cosine
  below EDGE_COS or on another object (the silhouettes, creases and contacts where reprojected
  points go wrong first and the ILV interpolation leaks).

A pixel seen through glass or in a mirror (its point ``delta``) does not move like the surface it
shows, so while the camera moves its reprojected colour lags and smears: in a moving view such a
point gets at least SPECULAR_MOVING (``specular_priority``; a class of its own, below a hole's 1).

The requested number of samples is then chosen by Floyd-Steinberg error diffusion
of the priority image scaled to that total (``dither.error_diffusion``), so samples
spread out in proportion to priority with no clumps.

The priority image is one kernel (``jit``); its numpy definition is the test oracle
``tests/core/oracles/render_cache.py``.
"""
from __future__ import annotations

import threading

import numpy as np

from .. import jit
from .points import MAX_AGE

EDGE_DEPTH = 0.05  # |d_q - d_p| > EDGE_DEPTH * min(d_p, d_q): a depth edge
EDGE_COS = 0.9     # n_p . n_q < EDGE_COS (both points with a normal): a crease
VARIANCE_ERROR = 0.1  # the relative standard error of a point's mean that gives it priority 1
UNKNOWN_STILL = 0.5   # a still view's point of unknown variance (fewer than reproject.VARIANCE_MIN_SAMPLES)
SPECULAR_MOVING = 0.5  # a moving view's point on a mirror or glass (what it shows moves otherwise)


def priority_image(frame, use_weight=True, still=False, edges=0.0, change=0.0, points=None, variance=None):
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

    ``variance``: (H, W) relative variances of the points' means (-1: unknown); by default
    ``frame.variance`` (none on a frame without one).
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
    variance = frame.variance if variance is None else variance
    with_variance = variance is not None
    variance_img = np.ascontiguousarray(variance, np.float32) if with_variance else none
    _priority_kernel(np.ascontiguousarray(frame.point), np.ascontiguousarray(frame.age),
                     np.ascontiguousarray(frame.weight), bool(use_weight), bool(still), np.float32(MAX_AGE),
                     np.float32(max(change, 0.0)), change_img, np.float32(max(edges, 0.0)), depth_img, with_points,
                     normal, obj, with_variance, variance_img, np.float32(1.0 / VARIANCE_ERROR), out)
    return out


def specular_priority(priority, frame, points, still):
    """``priority`` raised to SPECULAR_MOVING at the pixels whose point is on a mirror or glass
    (``points.delta``), in a moving view (``still`` False); ``priority`` itself otherwise."""
    if still or points is None or not points.delta.any():
        return priority
    slot = frame.point
    has = slot >= 0
    delta = np.zeros(slot.shape, bool)
    delta[has] = points.delta[slot[has]]
    if not delta.any():
        return priority
    return np.where(delta, np.maximum(priority, np.float32(SPECULAR_MOVING)), priority).astype(np.float32)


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


@jit.helper
def _has_row(point, y, H, W, has):
    """``has[1 + x]`` = 1 where row ``y`` has a point at x, 0 elsewhere (and for a row outside the image)."""
    if y < 0 or y >= H:
        for x in range(W):
            has[1 + x] = np.float32(0.0)
    else:
        for x in range(W):
            has[1 + x] = np.float32(1.0) if point[y, x] >= 0 else np.float32(0.0)


@jit.helper
def _point_row(point, age, weight, use_weight, still, max_age, change_w, change, edges, depth, with_points, normal, obj,
               with_variance, variance, inv_error, y, H, W, up, mid, down, col, dens, cnt, pm):
    """Row ``y``'s 3x3 point count ``cnt``, density ``dens`` and its points' priority ``pm[1 + x]`` (0 at holes),
    from the has-point rows ``up``, ``mid``, ``down`` (y - 1, y, y + 1)."""
    one = np.float32(1.0)
    zero = np.float32(0.0)
    unknown_still = np.float32(UNKNOWN_STILL)
    ins_y = np.float32(1 + (y > 0) + (y < H - 1))
    for x in range(W):  # points in the 3 pixels of each column (0/1 sums: exact in any order)
        col[1 + x] = up[1 + x] + mid[1 + x] + down[1 + x]
    for x in range(W):
        c = col[1 + x] + col[x] + col[2 + x]
        cnt[x] = c
        d = c / (ins_y * np.float32(1 + (x > 0) + (x < W - 1)))
        dens[x] = d
        v = max(np.float32(age[y, x]) / max_age, one - d)
        if use_weight:
            w = weight[y, x]
            v = v / max(w, np.float32(1e-6)) if w > 0 else one
        if change_w > 0:
            v = v + change_w * min(max(change[y, x], zero), one)
        if with_variance:  # (branch-free: the relative standard error where the variance is known)
            var = variance[y, x]
            err = min(np.sqrt(max(var, zero)) * inv_error, one)
            v = max(v, err) if var > 0 else (max(v, unknown_still) if still and var < 0 else v)
        pm[1 + x] = v if mid[1 + x] > zero else zero
    # the edges (issue 16), a loop of their own: the one above stays as fast without them (a maximum,
    # taken after the variance's as before it: the same value)
    if edges > 0:
        for x in range(W):
            if mid[1 + x] > zero and _on_edge(point, depth, with_points, normal, obj, y, x, H, W):
                pm[1 + x] = max(pm[1 + x], edges)


@jit.kernel
def _priority_kernel(point, age, weight, use_weight, still, max_age, change_w, change, edges, depth, with_points,
                     normal, obj, with_variance, variance, inv_error, out):
    """``priority_image`` in one sweep down the rows: row y + 1's points (their 3x3 density, age, W and the
    mitigations), then row y's holes from the rows y - 1, y, y + 1 (3x3 sums: each column's three, centre
    first, then the row's three, centre first). Rolling rows of W + 2 (a zero at each end), no image-sized
    temporaries."""
    H, W = point.shape
    one = np.float32(1.0)
    zero = np.float32(0.0)
    has = np.zeros((3, W + 2), np.float32)   # has-point rows, slot y % 3
    pm = np.zeros((3, W + 2), np.float32)    # the points' priorities (0 at holes), slot y % 3
    dens = np.zeros((2, W), np.float32)      # slot y % 2
    cnt = np.zeros((2, W), np.float32)
    col = np.zeros(W + 2, np.float32)
    colp = np.zeros(W + 2, np.float32)       # the column sums of ``pm`` of one row
    _has_row(point, 0, H, W, has[0])
    _has_row(point, 1, H, W, has[1])
    _point_row(point, age, weight, use_weight, still, max_age, change_w, change, edges, depth, with_points, normal, obj,
               with_variance, variance, inv_error, 0, H, W, has[2], has[0], has[1], col, dens[0], cnt[0], pm[0])
    for y in range(H):
        if y + 1 < H:  # the next row's points (its has-point row below first)
            _has_row(point, y + 2, H, W, has[(y + 2) % 3])
            _point_row(point, age, weight, use_weight, still, max_age, change_w, change, edges, depth, with_points, normal,
                       obj, with_variance, variance, inv_error, y + 1, H, W, has[y % 3], has[(y + 1) % 3],
                       has[(y + 2) % 3], col, dens[(y + 1) % 2], cnt[(y + 1) % 2], pm[(y + 1) % 3])
        else:
            pm[(y + 1) % 3, :] = zero
        if y == 0:
            pm[2, :] = zero  # (row -1)
        mid = pm[y % 3]
        up = pm[(y + 2) % 3]
        down = pm[(y + 1) % 3]
        hm = has[y % 3]
        d = dens[y % 2]
        c = cnt[y % 2]
        for x in range(W + 2):
            colp[x] = (mid[x] + up[x]) + down[x]
        for x in range(W):
            if hm[1 + x] > zero:
                v = mid[1 + x]
            elif still:
                v = one
            else:
                s = (colp[1 + x] + colp[x]) + colp[2 + x]
                v = max(one - d[x], s / max(c[x], one))
            out[y, x] = min(max(v, zero), one)


def choose_samples(priority, count, rng=None):
    """Pixel indices (flat, increasing) of ``count`` samples distributed by error diffusion of ``priority``.

    The priorities are scaled so that they add up to ``count`` (values above 1 saturate, so the
    rest is rescaled until it adds up), diffused (``dither.diffuse_samples``: the scaling, the
    diffusion and the list of chosen pixels in one sweep, its threshold modulated by noise from
    ``rng``: ``dither.threshold_noise``), and the few samples the diffusion
    loses at the image border are drawn at random in proportion to priority. The sums are taken
    in numpy's order (``_scaled_sum``): the same samples as the numpy form of these steps
    (``np.minimum(p * scale, 1).sum()`` ...), which the tests keep as the reference.
    """
    from .dither import diffuse_samples, threshold_noise  # noqa: PLC0415

    H, W = priority.shape
    count = int(min(max(count, 0), H * W))
    if count == 0:
        return np.zeros(0, np.int64)
    p = priority if priority.flags.c_contiguous else np.ascontiguousarray(priority)
    flat = p.reshape(-1)
    total, positive = _scaled_sum(flat, 1.0, np.inf)
    if total <= 0:
        p = np.ones((H, W), np.float32)
        flat = p.reshape(-1)
        total, positive = float(H * W), H * W
    scale = count / total
    for _ in range(8):
        got, _ = _scaled_sum(flat, scale, 1.0)
        if got >= count * 0.999 or got >= positive:
            break
        scale *= count / max(got, 1e-12)
    rng = rng if rng is not None else np.random.default_rng(0)
    chosen, idx = diffuse_samples(p, scale, 1.0, noise=threshold_noise(rng))
    # error diffusion loses the error pushed past the image border, so the count is off by a few
    # per cent at low densities: add (or drop) samples at random in proportion to priority
    if len(idx) > count:
        idx = rng.choice(idx, count, replace=False)
    elif len(idx) < count:
        need = count - len(idx)
        if 2 * need > H * W - len(idx):
            rest = np.flatnonzero(~chosen.reshape(-1))  # the pixels not chosen, in order
            w = flat[rest].astype(np.float64) + 1e-12
            extra = rng.choice(rest, need, replace=False, p=w / w.sum())
        else:
            cdf = _scratch(H * W)  # the running sum of the unchosen pixels' priority + 1e-12
            last = _unchosen_cdf_kernel(flat, chosen.reshape(-1), cdf)
            extra = _draw_without_replacement(cdf, last, need, rng)
        idx = np.concatenate([idx, extra])
    return np.sort(idx)


_SCRATCH = threading.local()
# rounds of batched draws ``_draw_without_replacement`` makes before it draws the rest at once: where
# the pixels left weigh a sliver of the total (a still view's few unsampled pixels of priority 0
# beside the chosen ones) nearly every batched draw lands on a pixel already taken, and the loop
# without this limit ran for minutes (Cornell Box 1, 256 x 256, 250 ms budget)
DRAW_ROUNDS = 16


def _scratch(n):
    """A float64 buffer of ``n`` kept for this thread's next call (a fresh image-sized array each
    frame costs as much in page faults as the pass that fills it)."""
    buf = getattr(_SCRATCH, "cdf", None)
    if buf is None or len(buf) != n:
        buf = _SCRATCH.cdf = np.empty(n)
    return buf


def _scaled_sum(flat, scale, cap):
    """(sum of min(flat * scale, cap) in float64, the count of positive values): the sum in
    numpy's order for a float64 array (``_pairwise_kernel``)."""
    out = np.zeros(2)
    _pairwise_kernel(flat, float(scale), float(cap), out)
    return float(out[0]), int(out[1])


PAIRWISE_BUFFER = 8192  # numpy's ufunc buffer: a reduction adds the pairwise sums of blocks this long in turn
PAIRWISE_BLOCK = 128    # numpy's pairwise summation: a block this long or shorter takes 8 running sums


@jit.helper
def _pairwise_leaf(flat, lo, n, scale, cap):
    """numpy's pairwise_sum of min(flat[lo:lo + n] * scale, cap) for n <= PAIRWISE_BLOCK: 8 running sums."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += min(flat[i] * scale, cap)
        return res
    r0, r1 = min(flat[lo] * scale, cap), min(flat[lo + 1] * scale, cap)
    r2, r3 = min(flat[lo + 2] * scale, cap), min(flat[lo + 3] * scale, cap)
    r4, r5 = min(flat[lo + 4] * scale, cap), min(flat[lo + 5] * scale, cap)
    r6, r7 = min(flat[lo + 6] * scale, cap), min(flat[lo + 7] * scale, cap)
    end = lo + n - n % 8
    i = lo + 8
    while i < end:
        r0 += min(flat[i] * scale, cap)
        r1 += min(flat[i + 1] * scale, cap)
        r2 += min(flat[i + 2] * scale, cap)
        r3 += min(flat[i + 3] * scale, cap)
        r4 += min(flat[i + 4] * scale, cap)
        r5 += min(flat[i + 5] * scale, cap)
        r6 += min(flat[i + 6] * scale, cap)
        r7 += min(flat[i + 7] * scale, cap)
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < lo + n:
        res += min(flat[i] * scale, cap)
        i += 1
    return res


@jit.kernel
def _pairwise_kernel(flat, scale, cap, out):
    """``out`` = (sum of min(flat * scale, cap), count of flat > 0), the sum as numpy's ``sum`` of a
    float64 array adds it: blocks of PAIRWISE_BUFFER in turn, each by pairwise summation (halves
    cut at a multiple of 8 until PAIRWISE_BLOCK long), here with an explicit stack of tasks."""
    positive = 0
    for i in range(flat.size):
        positive += 1 if flat[i] > 0 else 0
    todo = np.empty((64, 3), np.int64)  # (start, length, halves done) of the ranges still to add
    sums = np.empty(64)                 # the partial sums, in order
    total = 0.0
    for lo in range(0, flat.size, PAIRWISE_BUFFER):
        todo[0, 0], todo[0, 1], todo[0, 2] = lo, min(PAIRWISE_BUFFER, flat.size - lo), 0
        k = 1
        m = 0
        while k > 0:
            k -= 1
            a, n = todo[k, 0], todo[k, 1]
            if n <= PAIRWISE_BLOCK:
                sums[m] = _pairwise_leaf(flat, a, n, scale, cap)
                m += 1
            elif todo[k, 2] == 1:  # both halves added: their sum
                m -= 1
                sums[m - 1] = sums[m - 1] + sums[m]
            else:  # this range again after its halves, the first half on top
                n2 = n // 2
                n2 -= n2 % 8
                todo[k, 2] = 1
                todo[k + 1, 0], todo[k + 1, 1], todo[k + 1, 2] = a + n2, n - n2, 0
                todo[k + 2, 0], todo[k + 2, 1], todo[k + 2, 2] = a, n2, 0
                k += 3
        total += sums[0]
    out[0] = total
    out[1] = positive


@jit.kernel
def _unchosen_cdf_kernel(flat, chosen, cdf):
    """``cdf`` = the running sum over the pixels of their priority + 1e-12, 0 for the ``chosen``
    ones (each sum as ``np.cumsum(flat[rest].astype(np.float64) + 1e-12)`` over the unchosen pixels
    ``rest`` adds it, one after another: adding 0 changes no bit); returns the last unchosen pixel."""
    acc = 0.0
    last = -1
    for i in range(flat.size):
        free = not chosen[i]
        acc += (flat[i] * 1.0 + 1e-12) if free else 0.0
        cdf[i] = acc
        last = i if free else last
    return last


def _draw_without_replacement(cdf, last, k, rng):
    """``k`` pixels drawn one after another in proportion to their weights, the increments of
    ``cdf`` (each at most once; a pixel of weight 0 never): batches of draws with replacement,
    keeping each pixel's first draw that is not taken yet (the same distribution as
    ``rng.choice(pixels, k, replace=False, p=...)`` without its checks and normalisation over every
    pixel: a few per cent of a frame's samples are topped up this way, fewer than half the pixels
    left). ``last``: the last pixel of weight > 0 (where a draw at the very end goes)."""
    taken = np.zeros(len(cdf), bool)
    out = []
    need = k
    for _ in range(DRAW_ROUNDS):
        if need <= 0:
            break
        j = np.minimum(np.searchsorted(cdf, rng.random(2 * need + 8) * cdf[-1], side="right"), last)
        j = j[~taken[j]]
        _, first = np.unique(j, return_index=True)
        j = j[np.sort(first)][:need]
        taken[j] = True
        out.append(j)
        need -= len(j)
    if need > 0:  # the weight left is a sliver of the total (more draws than pixels of any priority):
        w = np.diff(cdf, prepend=0.0)  # the rest in proportion to their own weights
        rest = np.flatnonzero(~taken & (w > 0))
        need = min(need, len(rest))
        if need:
            out.append(rng.choice(rest, need, replace=False, p=w[rest] / w[rest].sum()))
    return np.concatenate(out) if out else np.zeros(0, np.int64)
