"""numpy forms of the render cache's compiled passes, kept as test oracles (issue 17: one form per pass).

Each function computes, array at a time, what the product's kernel computes (Walter et al. 1999,
2002; ``ilv_engine/render_cache/``):

* :func:`reproject`        ``reproject.reproject`` (z-buffer, back faces, depth culling, the edge ray test)
* :func:`fill_holes`       ``holes.fill_holes`` (3x3 tent, 7x7 box prefilter, growth passes)
* :func:`priority_image`   ``priority.priority_image`` (age, density, W, change, edges)
* :func:`error_diffusion`  ``dither.error_diffusion`` (the classical Floyd-Steinberg loop, in Python)
* :func:`pixel_filter`     ``reconstruction.pixel_filter``
* :func:`add`, :func:`grow_older`  ``points.PointCache.add`` and ``grow_older``

The kernels of ``reproject``, ``priority_image``, ``error_diffusion``, ``pixel_filter`` and the point
cache add in these functions' order and give the same bits; the hole filling sums in another order.
"""
from __future__ import annotations

import numpy as np

from ilv_engine.camera import inverse4, project
from ilv_engine.render_cache.points import MAX_AGE
from ilv_engine.render_cache.priority import EDGE_COS, EDGE_DEPTH, UNKNOWN_STILL, VARIANCE_ERROR
from ilv_engine.render_cache.reproject import ISOLATED, VARIANCE_FLOOR, VARIANCE_MIN_SAMPLES, Frame
from ilv_engine.sampling import pixel_taps

FILL_3X3 = ((1, 2, 1), (2, 4, 2), (1, 2, 1))
BOX_3X3 = ((1, 1, 1), (1, 1, 1), (1, 1, 1))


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
    """``reproject.reproject``: project the live points of ``points`` into ``camera``; z-buffer and depth-cull them.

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
    dsum = _neighbour_sum(np.where(has, depth2, 0.0).astype(np.float32), BOX_3X3)
    dcnt = _neighbour_sum(has.astype(np.float32), BOX_3X3)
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
        around = _neighbour_sum(nrm, BOX_3X3)  # the neighbourhood's normals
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
    change = np.where(has, points.change[slot], np.float32(0.0))
    # where in its pixel each winner projects (0.5, the centre, where empty)
    wpx, wpy, _ = project(camera, points.position[slot.ravel()])
    offset = np.stack([wpx - np.floor(wpx), wpy - np.floor(wpy)], -1).reshape(H, W, 2).astype(np.float32)
    offset[~has] = 0.5
    return Frame(color, depth2, point2, age, weight, count.reshape(H, W), change, offset,
                 frame_variance(points, point2))


def frame_variance(points, point):
    """``Frame.variance``: each pixel's point's relative variance of its mean, m2 / (n (n - 1)) /
    (lum(mean)^2 + VARIANCE_FLOOR) for n >= VARIANCE_MIN_SAMPLES samples; -1 (unknown) for fewer, empty pixels, or a
    cache without ``m2``."""
    out = np.full(point.shape, -1.0, np.float32)
    m2 = getattr(points, "m2", None)
    if m2 is None:
        return out
    has = point >= 0
    slot = point[has]
    n = points.samples[slot].astype(np.float64)
    rad = points.radiance[slot]
    f32 = np.float32
    lum = rad[:, 0] * f32(0.2126) + rad[:, 1] * f32(0.7152) + rad[:, 2] * f32(0.0722)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = m2[slot].astype(np.float64) / (n * (n - 1.0)) / (lum.astype(np.float64) ** 2 + VARIANCE_FLOOR)
    out[has] = np.where(n >= VARIANCE_MIN_SAMPLES, v, -1.0).astype(np.float32)
    return out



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


def fill_holes(frame, surface=None, points=None):
    """``holes.fill_holes``: 3x3 weighted, 7x7 prefilter where sparse, then growth passes.

    Each filter runs as a gather over the pixels that need it when they are few (a sixth of a
    jittered point set's pixels end up empty after a small camera move), over the whole image
    when they are many. With ``surface`` and ``points``: :func:`_surface_fill`.
    """
    has = ~frame.empty
    hole = ~has
    n_holes = int(hole.sum())
    frame.unfilled = np.zeros(hole.shape, bool)
    if surface is not None and points is not None:
        return _surface_fill(frame, surface, points)
    if n_holes == 0 or n_holes == hole.size:  # nothing to fill, or nothing to fill from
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


def _shifted(a, dy, dx, fill):
    """``a[y + dy, x + dx]`` at each pixel (y, x), ``fill`` outside the image."""
    H, W = a.shape[:2]
    out = np.full_like(a, fill)
    ys, yd = slice(max(dy, 0), H + min(dy, 0)), slice(max(-dy, 0), H + min(-dy, 0))
    xs, xd = slice(max(dx, 0), W + min(dx, 0)), slice(max(-dx, 0), W + min(-dx, 0))
    out[yd, xd] = a[ys, xs]
    return out


def _surface_images(frame, surface, points):
    """Each pixel's surface: (kind, object, normal, depth, position) of its point or its traced hole."""
    from ilv_engine.render_cache.holes import BACKGROUND, SURFACE, UNKNOWN

    has = ~frame.empty
    slot = np.where(has, frame.point, 0)
    pn = points.normal[slot]
    kind = np.where(has, np.where((pn == 0).all(-1), BACKGROUND, SURFACE),
                    np.where(~surface.mask, UNKNOWN, np.where(np.isfinite(surface.depth), SURFACE, BACKGROUND)))
    return (kind, np.where(has, points.object[slot], surface.object),
            np.where(has[..., None], pn, surface.normal).astype(np.float32),
            np.where(has, frame.depth, surface.depth).astype(np.float32),
            np.where(has[..., None], points.position[slot], surface.position).astype(np.float32))


def same_surface(p, q):
    """``holes._same_surface`` of the images ``p`` (the holes) and ``q`` (their neighbours), as
    ``_surface_images`` gives them: where q lies on p's surface."""
    from ilv_engine.render_cache.holes import BACKGROUND, SAME_DEPTH, SAME_NORMAL, SAME_PLANE, SURFACE, UNKNOWN

    kp, op, n_p, dp, xp = p
    kq, oq, nq, dq, xq = q
    c = n_p[..., 0] * nq[..., 0] + n_p[..., 1] * nq[..., 1] + n_p[..., 2] * nq[..., 2]
    d = xq - xp
    plane = n_p[..., 0] * d[..., 0] + n_p[..., 1] * d[..., 1] + n_p[..., 2] * d[..., 2]
    with np.errstate(invalid="ignore"):  # inf depths of background pixels: masked by their kind
        on = ((np.abs(c) >= np.float32(SAME_NORMAL))
              & ((np.abs(dq - dp) <= np.float32(SAME_DEPTH) * dp) | (np.abs(plane) <= np.float32(SAME_PLANE) * dp)))
    return ((kp == UNKNOWN) | ((kp == BACKGROUND) & (kq == BACKGROUND))
            | ((kp == SURFACE) & (kq == SURFACE) & (oq == op) & on))


def _neighbour_mean(color, source, images, radius, tent, blind=False):
    """Weighted colour sum and weight over each pixel's (2 radius + 1)^2 window of the ``source``
    pixels on its surface (any, with ``blind``), in the kernel's order (rows, then columns)."""
    fills = (-1, -1, 0, np.inf, 0)
    num = np.zeros(color.shape, np.float32)
    den = np.zeros(color.shape[:2], np.float32)
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            q = tuple(_shifted(a, dy, dx, f) for a, f in zip(images, fills))
            ok = _shifted(source, dy, dx, False)
            if not blind:
                ok &= same_surface(images, q)
            w = np.float32((2 - abs(dy)) * (2 - abs(dx)) if tent else 1.0)
            num += np.where(ok[..., None], w * _shifted(color, dy, dx, 0.0), np.float32(0.0))
            den += np.where(ok, w, np.float32(0.0))
    return num, den


def _surface_fill(frame, surface, points):
    """``holes.fill_holes`` with surfaces: the 3x3 tent, else the 7x7 box, over the points on each
    hole's surface; then rings of 8-neighbour tent means over the compatible known pixels until
    none is added, then the same over any known pixels. ``frame.unfilled``: the holes the 3x3
    and 7x7 left."""
    has = ~frame.empty
    hole = ~has
    if not hole.any() or hole.all():
        frame.unfilled = hole.copy()
        return frame
    images = _surface_images(frame, surface, points)
    color = frame.color.astype(np.float32).copy()
    known = has.copy()
    for radius, tent in ((1, True), (3, False)):
        num, den = _neighbour_mean(color, has, images, radius, tent)
        ok = ~known & (den > 0)
        color[ok] = num[ok] / den[ok, None]
        known |= ok
    frame.unfilled = ~known
    for blind in (False, True):
        while True:
            num, den = _neighbour_mean(color, known, images, 1, True, blind)
            ok = ~known & (den > 0)
            if not ok.any():
                break
            color[ok] = num[ok] / den[ok, None]
            known |= ok
    frame.color = color
    return frame


def _edges(frame, points=None):
    """(H, W) bool: points with a point in their 3x3 more than EDGE_DEPTH nearer or farther (relative),
    of another object or (both with a normal) a normal at a cosine below EDGE_COS."""
    has = ~frame.empty
    H, W = has.shape
    slot = np.where(has, frame.point, 0)
    pad = lambda a, v: np.pad(a, ((1, 1), (1, 1)) + ((0, 0),) * (a.ndim - 2), constant_values=v)  # noqa: E731
    d, hp = pad(frame.depth.astype(np.float32), np.inf), pad(has, False)
    if points is not None:
        n = pad(np.where(has[..., None], points.normal[slot], np.float32(0.0)).astype(np.float32), 0.0)
        o = pad(np.where(has, points.object[slot], -1), -1)
    edge = np.zeros((H, W), bool)
    centre = (slice(1, H + 1), slice(1, W + 1))
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy == dx == 0:
                continue
            nb = (slice(1 + dy, H + 1 + dy), slice(1 + dx, W + 1 + dx))
            both = has & hp[nb]
            with np.errstate(invalid="ignore"):  # inf - inf between holes (not points: masked below)
                e = np.abs(d[nb] - d[centre]) > np.float32(EDGE_DEPTH) * np.minimum(d[centre], d[nb])
            if points is not None:
                e |= (o[centre] >= 0) & (o[nb] >= 0) & (o[centre] != o[nb])
                a, b = n[centre], n[nb]
                cos = a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]
                e |= (a != 0).any(-1) & (b != 0).any(-1) & (cos < np.float32(EDGE_COS))
            edge |= both & e
    return edge


def priority_image(frame, use_weight=True, still=False, edges=0.0, change=0.0, points=None, variance=None):
    """``priority.priority_image``: age, density, 1 / W, + change, edges raised, the relative standard
    error of the mean / VARIANCE_ERROR (capped at 1) raised; holes from their 3x3's emptiness or
    neighbours."""
    has = ~frame.empty
    p = frame.age.astype(np.float32) / MAX_AGE
    inside = _neighbour_sum(np.ones(has.shape, np.float32), BOX_3X3)  # fewer neighbours at the border
    around = _neighbour_sum(has.astype(np.float32), BOX_3X3)  # points in each 3x3
    density = around / inside
    p = np.maximum(p, 1.0 - density)
    if use_weight:
        w = frame.weight
        p = np.where(w > 0, p / np.maximum(w, 1e-6), 1.0)
    p = p.astype(np.float32)
    if change > 0 and frame.change is not None:
        p = np.where(has, p + np.float32(change) * np.clip(frame.change, 0, 1).astype(np.float32), p)
    if edges > 0:
        p = np.where(_edges(frame, points), np.maximum(p, np.float32(edges)), p)
    variance = frame.variance if variance is None else variance
    if variance is not None:
        var = np.asarray(variance, np.float32)
        err = np.minimum(np.sqrt(np.maximum(var, 0)) * np.float32(1.0 / VARIANCE_ERROR), np.float32(1.0))
        p = np.where(has & (var > 0), np.maximum(p, err), p)
        if still:  # a point of unknown variance (fewer than VARIANCE_MIN_SAMPLES samples) in a still view
            p = np.where(has & (var < 0), np.maximum(p, np.float32(UNKNOWN_STILL)), p)
    if still:
        p = np.where(has, p, 1.0)
    else:
        nb = _neighbour_sum(np.where(has, p, 0.0).astype(np.float32), BOX_3X3) / np.maximum(around, 1)
        p = np.where(has, p, np.maximum(1.0 - density, nb))
    return np.clip(p, 0.0, 1.0).astype(np.float32)


def error_diffusion(values, threshold=0.5, noise=None):
    """``dither.error_diffusion``: the classical loop (Floyd & Steinberg 1976), pushing each error forward;
    ``noise``: a table added to the threshold, tiled over the image."""
    v = np.asarray(values, np.float64).copy()
    H, W = v.shape
    out = np.zeros((H, W), bool)
    t = np.full((H, W), float(threshold))
    if noise is not None:
        n = np.asarray(noise, np.float64)
        t += np.tile(n, (H // n.shape[0] + 1, W // n.shape[1] + 1))[:H, :W]
    for y in range(H):
        for x in range(W):
            on = v[y, x] >= t[y, x]
            out[y, x] = on
            e = v[y, x] - on
            if x + 1 < W:
                v[y, x + 1] += e * 7 / 16
            if y + 1 < H:
                if x > 0:
                    v[y + 1, x - 1] += e * 3 / 16
                v[y + 1, x] += e * 5 / 16
                if x + 1 < W:
                    v[y + 1, x + 1] += e * 1 / 16
    return out


def pixel_filter(image, filter_width=1.5, filter_type="BLACKMAN_HARRIS", offset=None):
    """``reconstruction.pixel_filter``: two separable passes of shifted sums, renormalised at the border;
    with ``offset`` :func:`offset_pixel_filter`."""
    taps = pixel_taps(float(filter_width), str(filter_type))
    if len(taps) == 1:
        return image
    if offset is not None:
        return offset_pixel_filter(image, filter_width, filter_type, offset, len(taps) // 2)
    img = np.asarray(image, np.float32)
    H, W = img.shape[:2]
    out = separable_taps(separable_taps(img, taps, 0), taps, 1)
    ones = np.ones(max(H, W), np.float32)
    norm = np.outer(separable_taps(ones[:H], taps, 0), separable_taps(ones[:W], taps, 0))
    return out / norm[..., None]


def offset_pixel_filter(image, filter_width, filter_type, offset, radius):
    """``reconstruction.pixel_filter`` with ``offset``: every sample (x + ox, y + oy) within ``radius``
    pixels weighted by the continuous filter (``sampling.filter_weight``, float64) at its distance in
    x times that in y from the output pixel's centre, normalised by the weights' sum."""
    from ilv_engine.sampling import filter_weight

    img = np.asarray(image, np.float64)
    off = np.nan_to_num(np.clip(np.asarray(offset, np.float64), 0.0, 1.0))
    H, W = img.shape[:2]
    num = np.zeros(img.shape, np.float64)
    den = np.zeros((H, W), np.float64)
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            # output pixel p gathers q = p + (dx, dy): its sample lies d + o - 0.5 from p's centre
            wx = filter_weight(dx + _shifted(off[..., 0], dy, dx, np.nan) - 0.5, filter_width, filter_type)
            wy = filter_weight(dy + _shifted(off[..., 1], dy, dx, np.nan) - 0.5, filter_width, filter_type)
            w = wx * wy  # (outside the image the offset is nan: no sample, weight 0)
            num += w[..., None] * _shifted(img, dy, dx, 0.0)
            den += w
    return np.where(den[..., None] > 0, num / np.where(den > 0, den, 1.0)[..., None], img).astype(np.float32)


def add(points, position, radiance, weight=None, obj=None, view=-1, normal=None, change=None):
    """``PointCache.add`` on ``points``: dead slots first (in slot order), then the oldest live ones."""
    n = len(position)
    if n == 0:
        return np.zeros(0, np.int64)
    cap = points.capacity
    if n > cap:
        position, radiance = position[-cap:], radiance[-cap:]
        weight = None if weight is None else weight[-cap:]
        obj = None if obj is None else obj[-cap:]
        normal = None if normal is None else normal[-cap:]
        change = None if change is None else change[-cap:]
        n = cap
    free = np.nonzero(~points.alive)[0]
    if len(free) >= n:
        slots = free[:n]
    else:
        alive = np.nonzero(points.alive)[0]
        oldest = alive[np.argsort(-points.age[alive].astype(np.int16), kind="stable")[:n - len(free)]]
        slots = np.concatenate([free, oldest])
    points.position[slots] = position
    points.radiance[slots] = radiance
    points.age[slots] = 0
    points.weight[slots] = 1.0 if weight is None else weight
    points.object[slots] = -1 if obj is None else obj
    points.normal[slots] = 0.0 if normal is None else normal
    points.samples[slots] = 1
    points.view[slots] = view
    points.mixed[slots] = False
    points.alive[slots] = True
    points.change[slots] = 0.0 if change is None else change
    return slots


def grow_older(points, slots=None, amount=1):
    """``PointCache.grow_older`` on ``points``: the live ones (among ``slots``) age; MAX_AGE evicts."""
    idx = np.nonzero(points.alive)[0]
    if slots is not None:
        idx = np.intersect1d(idx, np.asarray(slots))
    a = points.age[idx].astype(np.int16) + int(amount)
    points.age[idx] = np.minimum(a, MAX_AGE).astype(np.uint8)
    points.alive[idx[a >= MAX_AGE]] = False


def hole_guide(tone, count, surface, keep=None, target=16, radius=3, sigma=2.0, same_normal=0.9, same_plane=0.01):
    """``reconstruction.hole_guide``: each reached hole's tone is the fill of the samples' log-luminance,
    its variance the median one-sample variance (v x n) of the pixels of 1 to 7 samples."""
    t = np.array(tone, np.float32)
    n = np.asarray(count)
    few = (n > 0) & (n < 8) & np.isfinite(t[..., 1])
    if not few.any():
        return t
    log_lum = np.zeros(n.shape + (3,))
    log_lum[..., 0] = t[..., 0]
    guess, unreached = surface_filter(log_lum, n, surface, keep, target, radius, sigma, 0.0, same_normal, same_plane,
                                      fill=True)
    filled = (n <= 0) & ~unreached & (True if keep is None else ~np.asarray(keep, bool))
    t[..., 0][filled] = guess[..., 0][filled]
    t[..., 1][filled] = np.median(t[..., 1][few] * n[few])
    return t


def surface_filter(image, count, surface, keep=None, target=16, radius=3, sigma=2.0, hole_weight=0.25,
                   same_normal=0.9, same_plane=0.01, fill=False, tone=None, range_sigma=2.0, range_cut=4.0):
    """``reconstruction.surface_filter`` as sums over shifted images (float64): the row pass, then the
    column pass, each with the width of the pixel its sum is centred on. ``fill``: ``surface_fill``
    (the holes weigh 0, a background hole takes the background's mean), returning (image, unreached).
    ``tone``: ``range_guide``'s, the range term's Lorentzian on the taps off the centre, on a surface."""
    if fill:
        hole_weight = 0.0
        if tone is not None:
            tone = hole_guide(tone, count, surface, keep, target, radius, sigma, same_normal, same_plane)
    img = np.asarray(image, np.float64)
    H, W = count.shape
    keep = np.zeros((H, W), bool) if keep is None else np.asarray(keep, bool)
    n = np.asarray(count)
    d = surface.depth.astype(np.float64)
    nrm = surface.normal.astype(np.float64)
    pos = surface.position.astype(np.float64)
    m = np.maximum(n, 1).astype(np.float64)
    s2 = sigma ** 2 * np.maximum(target / m - 1.0, 0.0) / (target - 1.0)
    low = n < target
    sample_weight = np.where(n > 0, n, hole_weight).astype(np.float64)

    def weight(k):  # the 1D Gaussian at offset k of each pixel (1 at 0 for a pixel of target samples or more)
        with np.errstate(divide="ignore", invalid="ignore"):
            g = np.exp(-0.5 * k * k / np.maximum(s2, 1e-30))
        g = np.where(g < 1e-4, 0.0, g).astype(np.float32).astype(np.float64)
        return np.where(low, g, 1.0 if k == 0 else 0.0)

    def on_surface(dy, dx):
        q_obj = _shifted(surface.object, dy, dx, -2)
        q_d = _shifted(d, dy, dx, np.inf)
        q_n = _shifted(nrm, dy, dx, 0.0)
        q_p = _shifted(pos, dy, dx, 0.0)
        plane = np.abs(np.einsum("ijk,ijk->ij", nrm, q_p - pos))
        same = ((q_obj == surface.object) & np.isfinite(q_d) & (np.einsum("ijk,ijk->ij", nrm, q_n) >= same_normal)
                & (plane <= same_plane * d))
        if fill:  # a background pixel: the background's pixels
            same = np.where(np.isfinite(d), same, ~np.isfinite(q_d))
        return same | ((dy == 0) & (dx == 0))

    # the pixels whose row sums the column pass reads, and those it replaces (with ``fill`` background holes
    # too, and the kept pixels are the others' neighbours: only their own value stays)
    summed = np.ones((H, W), bool) if fill else ~keep & np.isfinite(d)
    surf = ~keep & (np.isfinite(d) | (fill & (n <= 0)))
    excluded = np.zeros((H, W), bool) if fill else keep

    def ranged(dy, dx):  # the range term of each pixel against its neighbour at (dy, dx)
        if tone is None or (dy == 0 and dx == 0):
            return 1.0
        t = tone.astype(np.float32)
        v = t[..., 1] + _shifted(t[..., 1], dy, dx, np.inf) + np.float32(1e-12)
        dl = t[..., 0] - _shifted(t[..., 0], dy, dx, 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            q = dl.astype(np.float64) ** 2 / (range_sigma ** 2 * v.astype(np.float64))
            r = 1.0 / (1.0 + q)
        r = np.where((n <= 0) & (q > range_cut ** 2 / range_sigma ** 2), 0.0, r)  # (a hole's guess: none that far)
        # (a sample is not held apart from a hole's guess: hole_guide's tone serves the holes' own sums)
        guess = (n > 0) & (_shifted(n, dy, dx, 1) <= 0)
        return np.where(np.isfinite(t[..., 1]) & np.isfinite(v) & np.isfinite(d) & ~guess, r, 1.0)
    rows = np.zeros((H, W, 4))
    for dx in range(-radius, radius + 1):
        w = (weight(dx) * on_surface(0, dx) * ~_shifted(excluded, 0, dx, True) * _shifted(sample_weight, 0, dx, 0.0)
             * ranged(0, dx))
        w = np.where(summed, w, 0.0)
        rows[..., :3] += w[..., None] * _shifted(img, 0, dx, 0.0)
        rows[..., 3] += w
    num = np.zeros((H, W, 4))
    for dy in range(-radius, radius + 1):
        w = weight(dy) * on_surface(dy, 0) * ~_shifted(excluded, dy, 0, True) * ranged(dy, 0)
        num += w[..., None] * _shifted(rows, dy, 0, 0.0)
    out = img.copy()
    filt = low & surf & (num[..., 3] > 0)
    out[filt] = num[filt, :3] / num[filt, 3:4]
    if fill:
        return out, (n <= 0) & ~keep & ~filt
    return out


def clamp_fireflies(image, count, radius, target=16, ratio=4.0, floor=0.01, vouch=None):
    """``fireflies.clamp_fireflies``: each pixel of 0 < count < target samples scaled down to ratio x (the
    largest luminance of the other sampled pixels in its (2 radius + 1)^2 window that ``vouch`` + floor),
    where it has such a pixel (the window shifted over the image, array at a time)."""
    img = np.asarray(image, np.float32)
    H, W = img.shape[:2]
    lum = np.maximum(img @ np.array([0.2126, 0.7152, 0.0722], np.float32), 0.0).astype(np.float32)
    n = np.asarray(count).reshape(H, W)
    ok = (n > 0) if vouch is None else (n > 0) & np.asarray(vouch, bool)
    v = np.where(ok, lum, np.float32(-1.0))
    m = np.full((H, W), -1.0, np.float32)
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            if dy or dx:
                m = np.maximum(m, _shifted(v, dy, dx, np.float32(-1.0)))
    bound = np.float32(ratio) * (m + np.float32(floor))
    hit = (n > 0) & (n < target) & (m >= 0) & (lum > bound)
    out = img.copy()
    out[hit] *= (bound[hit] / lum[hit])[:, None]
    return out, int(hit.sum())
