"""Temporal flicker of a camera motion's frames (issue 16): how much an image sequence changes
from frame to frame where the scene it shows does not.

A static scene's radiance at a surface point does not change while the camera moves (the diffuse
part; a glossy lobe moves with the eye, which the reference shows too). So each frame k is compared
with frame k-1 *reprojected*: every pixel's first hit, seen from the camera of frame k-1, fetches
that frame's colour there (``warp_previous``). Where the warp is trustworthy (the same surface seen,
away from depth and object edges) the difference is the method's flicker: records appearing and
changing, the render cache's reprojection blur and resampled noise. The figure
(``temporal_flicker``) is the mean absolute luminance change over those pixels relative to their
mean luminance, ``sum_p |lum(I_k) - lum(W(I_{k-1}))| / sum_p lum(R_k)``; the same figure of a
reference orbit (Cycles, each frame converged) is the scale it is judged by: issue 16's target is
within 1.5 x the reference's own, whose flicker is its remaining noise and the view-dependent
shading. With references, pixels where the reference itself changes (a moving highlight) leave the
mask too. Everything is vectorized numpy over whole frames; the first hits come from the scene's
``tracer.Tracer`` (no bpy).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import generate_rays, project
from .render_cache.gbuffer import trace_pixels
from .sampling import luminance

DEPTH_EDGE = 0.01        # a neighbouring pixel's hit off this pixel's plane by over 1 % of its distance: a depth edge
NORMAL_EDGE = 0.9        # ... or whose normal's cosine with this pixel's is below this: a crease, another object
SAME_DEPTH = 0.01        # the previous frame sees the same surface: its hit's plane within 1 % of the distance ...
SAME_NORMAL = 0.9        # ... and normals within acos(0.9) = 26 degrees (or the very same triangle)


@dataclass
class FirstHits:
    """The first surface seen through each pixel centre of a camera (``first_hits``)."""

    position: np.ndarray  # (H, W, 3) float32 world position (0 for background)
    normal: np.ndarray    # (H, W, 3) float32 unit geometric normal facing the eye (0 for background)
    prim: np.ndarray      # (H, W) int32 triangle index, -1 for background
    depth: np.ndarray     # (H, W) float32 distance along the ray from its origin (inf for background)

    @property
    def hit(self):
        return self.prim >= 0


def first_hits(tracer, camera):
    """:class:`FirstHits` of the primary rays through the pixel centres (x + 0.5, y + 0.5) of
    ``camera`` (``camera.generate_rays``: unit directions from the near plane), traced by ``tracer``
    (a ``tracer.Tracer``; its alpha test applies). ``depth`` is the hit's distance from the ray's
    origin; ``normal`` the hit triangle's geometric normal, flipped to face the ray's origin."""
    H, W = int(camera.height), int(camera.width)
    yy, xx = np.mgrid[0:H, 0:W]
    hits, _, _, position, normal = trace_pixels(tracer, camera, xx.ravel(), yy.ravel())
    return FirstHits(position.reshape(H, W, 3), normal.reshape(H, W, 3), hits.prim.reshape(H, W).astype(np.int32),
                     np.where(hits.hit, hits.t, np.float32(np.inf)).astype(np.float32).reshape(H, W))


def edge_pixels(hits):
    """(H, W) bool: pixels within 1 px of a depth or object edge: some pixel of their 3 x 3
    neighbourhood sees background where they see a surface (or the reverse), a hit off their
    surface's plane by more than ``DEPTH_EDGE`` (1 %) of their hit distance (a depth step; one plane
    seen at a grazing angle, whose neighbouring hits lie far apart in depth, is none), or a surface
    whose normal's cosine with theirs is below ``NORMAL_EDGE`` (a crease, another object's face)."""
    H, W = hits.prim.shape
    hit = np.pad(hits.hit, 1, mode="edge")
    position = np.pad(hits.position.astype(np.float64), ((1, 1), (1, 1), (0, 0)), mode="edge")
    normal = np.pad(hits.normal.astype(np.float64), ((1, 1), (1, 1), (0, 0)), mode="edge")
    c_hit, c_position, c_normal = hit[1:-1, 1:-1], position[1:-1, 1:-1], normal[1:-1, 1:-1]
    limit = DEPTH_EDGE * np.where(hits.hit, hits.depth, 0.0)
    edge = np.zeros((H, W), bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dx == dy == 0:
                continue
            s = (slice(1 + dy, 1 + dy + H), slice(1 + dx, 1 + dx + W))
            n_hit, n_position, n_normal = hit[s], position[s], normal[s]
            step = np.abs(np.einsum("ijc,ijc->ij", c_normal, n_position - c_position)) > limit
            crease = np.einsum("ijc,ijc->ij", c_normal, n_normal) < NORMAL_EDGE
            edge |= (c_hit != n_hit) | (c_hit & n_hit & (step | crease))
    return edge


def bilinear(image, px, py):
    """``image`` (H, W, C) sampled bilinearly at continuous pixel coordinates (px, py) (pixel
    centres at x + 0.5), the border pixels extended."""
    H, W = image.shape[:2]
    u = np.clip(np.asarray(px, np.float64) - 0.5, 0.0, W - 1.0)
    v = np.clip(np.asarray(py, np.float64) - 0.5, 0.0, H - 1.0)
    x0 = np.minimum(np.floor(u).astype(np.int64), W - 2) if W > 1 else np.zeros(u.shape, np.int64)
    y0 = np.minimum(np.floor(v).astype(np.int64), H - 2) if H > 1 else np.zeros(v.shape, np.int64)
    x1, y1 = np.minimum(x0 + 1, W - 1), np.minimum(y0 + 1, H - 1)
    fx, fy = (u - x0)[:, None], (v - y0)[:, None]
    img = np.asarray(image, np.float64)
    return ((img[y0, x0] * (1 - fx) + img[y0, x1] * fx) * (1 - fy)
            + (img[y1, x0] * (1 - fx) + img[y1, x1] * fx) * fy)


def warp_previous(image_prev, hits_prev, cam_prev, hits_cur, cam_cur):
    """The previous frame seen from the current camera: ``(warped (H, W, 3), valid (H, W) bool)``.

    Each current pixel's first hit x (``hits_cur``) is projected into ``cam_prev``
    (``camera.project``) and ``image_prev`` sampled bilinearly there (``bilinear``). ``valid``
    where the hit lands inside the previous picture, in front of its camera, the previous frame's
    first hit at that pixel is the same surface (the same triangle, or x off the plane of that
    hit by less than ``SAME_DEPTH`` = 1 % of x's distance from that camera's ray origin, the
    normals agreeing within ``SAME_NORMAL``: x was not hidden there), and neither pixel is within
    1 px of a depth or object edge of its frame (``edge_pixels``: the four pixels sampled show the
    same surface). ``cam_cur`` gives the picture's size. Invalid pixels are 0 in ``warped``."""
    H, W = int(cam_cur.height), int(cam_cur.width)
    Hp, Wp = int(cam_prev.height), int(cam_prev.width)
    img = np.asarray(image_prev, np.float64)[..., :3]
    if img.shape != (Hp, Wp, 3) or hits_prev.prim.shape != (Hp, Wp) or hits_cur.prim.shape != (H, W):
        raise ValueError(f"previous image {img.shape}, its hits {hits_prev.prim.shape} and the current hits "
                         f"{hits_cur.prim.shape} do not match the cameras ({Hp} x {Wp}, {H} x {W})")
    warped = np.zeros((H * W, 3), np.float64)
    valid = np.zeros(H * W, bool)
    idx = np.nonzero((hits_cur.hit & ~edge_pixels(hits_cur)).ravel())[0]
    x = hits_cur.position.reshape(-1, 3)[idx].astype(np.float64)
    px, py, view_depth = project(cam_prev, x)
    inside = (view_depth > 0) & (px >= 0) & (px < Wp) & (py >= 0) & (py < Hp)
    idx, x, px, py = idx[inside], x[inside], px[inside], py[inside]
    ix = np.clip(np.floor(px).astype(np.int64), 0, Wp - 1)
    iy = np.clip(np.floor(py).astype(np.int64), 0, Hp - 1)
    o, _ = generate_rays(cam_prev, px, py)
    dist = np.linalg.norm(x - o, axis=1)
    same_prim = hits_prev.prim[iy, ix] == hits_cur.prim.ravel()[idx]
    n_prev = hits_prev.normal[iy, ix].astype(np.float64)
    close = np.abs(np.einsum("ij,ij->i", n_prev, x - hits_prev.position[iy, ix])) < SAME_DEPTH * dist
    agree = np.einsum("ij,ij->i", n_prev, hits_cur.normal.reshape(-1, 3)[idx]) > SAME_NORMAL
    ok = (same_prim | (close & agree)) & ~edge_pixels(hits_prev)[iy, ix]
    idx = idx[ok]
    warped[idx] = bilinear(img, px[ok], py[ok])
    valid[idx] = True
    return warped.reshape(H, W, 3), valid.reshape(H, W)


def _box3(image):
    """``image`` (H, W, C) averaged over each pixel's 3 x 3 neighbourhood (the border extended)."""
    a = np.asarray(image, np.float64)
    H, W = a.shape[:2]
    p = np.pad(a, ((1, 1), (1, 1)) + ((0, 0),) * (a.ndim - 2), mode="edge")
    return sum(p[1 + dy:1 + dy + H, 1 + dx:1 + dx + W] for dy in (-1, 0, 1) for dx in (-1, 0, 1)) / 9.0


def _relative_change(current, warped, mask, scale):
    """mean |lum(current) - lum(warped)| over ``mask`` / mean lum(scale) over it (0 where nothing changed)."""
    change = float(np.abs(luminance(current[..., :3]) - luminance(warped))[mask].mean())
    level = float(luminance(scale[..., :3])[mask].mean())
    if change == 0.0:
        return 0.0
    return change / max(level, 1e-12)


def temporal_flicker(images, cameras, tracer, references=None, static_tolerance=0.1):
    """Temporal flicker of the frames ``images`` (each (H, W, 3) linear radiance) seen by ``cameras``
    in a static scene traced by ``tracer`` (``tracer.Tracer``), optionally against ``references``
    (the same frames converged, e.g. Cycles).

    Per consecutive pair (k-1, k): ``F_k = mean_M |lum(I_k) - lum(W(I_{k-1}))| / mean_M lum(R_k)``
    with W the warp of frame k-1 to camera k (``warp_previous``), R the reference (I itself without
    references) and M the mask: the warp's ``valid`` pixels and, with references, those where the
    reference is static: ``|lum(B(R_k)) - lum(W(B(R_{k-1})))| <= static_tolerance (lum(B(R_k)) + 0.01)``
    with B a 3 x 3 box blur (the references' own noise must not decide the mask).

    Returns ``{"flicker": mean F over the pairs, "per_pair": [F_1, ...], "reference_flicker": the
    same figure of the references over the same masks (None without), "ratio": flicker /
    reference_flicker (None without; issue 16's target is <= 1.5), "mask_share": the mean share of
    pixels in the mask}``. A pair whose mask is empty has F = NaN and is left out of the means (all
    NaN when every pair's is).
    """
    images = [np.asarray(im, np.float64) for im in images]
    cameras = list(cameras)
    if len(images) != len(cameras) or len(images) < 2:
        raise ValueError(f"temporal_flicker needs two or more frames and a camera for each "
                         f"({len(images)} images, {len(cameras)} cameras)")
    refs = None if references is None else [np.asarray(r, np.float64) for r in references]
    if refs is not None and len(refs) != len(images):
        raise ValueError(f"{len(refs)} references for {len(images)} frames")
    for k, cam in enumerate(cameras):
        for what, frames in (("image", images), ("reference", refs)):
            if frames is not None and frames[k].shape[:2] != (int(cam.height), int(cam.width)):
                raise ValueError(f"{what} {k} is {frames[k].shape[:2]}, its camera {cam.height} x {cam.width}")
    hits = [first_hits(tracer, cam) for cam in cameras]
    blurred = None if refs is None else [_box3(r[..., :3]) for r in refs]
    per_pair, ref_pair, shares = [], [], []
    for k in range(1, len(images)):
        warped, mask = warp_previous(images[k - 1], hits[k - 1], cameras[k - 1], hits[k], cameras[k])
        if refs is not None:
            ref_warped, _ = warp_previous(refs[k - 1], hits[k - 1], cameras[k - 1], hits[k], cameras[k])
            blur_warped, _ = warp_previous(blurred[k - 1], hits[k - 1], cameras[k - 1], hits[k], cameras[k])
            lum_now = luminance(blurred[k])
            mask &= np.abs(lum_now - luminance(blur_warped)) <= static_tolerance * (lum_now + 0.01)
        shares.append(float(mask.mean()))
        if not mask.any():
            per_pair.append(float("nan"))
            ref_pair.append(float("nan"))
            continue
        scale = images[k] if refs is None else refs[k]
        per_pair.append(_relative_change(images[k], warped, mask, scale))
        if refs is not None:
            ref_pair.append(_relative_change(refs[k], ref_warped, mask, refs[k]))

    def mean(values):  # over the pairs with a mask (a NaN of a NaN image stays NaN)
        kept = [v for v, share in zip(values, shares) if share > 0]
        return float(np.mean(kept)) if kept else float("nan")

    flicker = mean(per_pair)
    reference = None if refs is None else mean(ref_pair)
    ratio = None
    if reference is not None:
        if not (np.isfinite(reference) and np.isfinite(flicker)):
            ratio = float("nan")  # no pair had a mask (nothing static in view), or a NaN image
        else:
            ratio = flicker / reference if reference > 0 else (1.0 if flicker == 0 else float("inf"))
    return {"flicker": flicker, "per_pair": per_pair, "reference_flicker": reference, "ratio": ratio,
            "mask_share": float(np.mean(shares))}
