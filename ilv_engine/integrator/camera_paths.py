"""Camera paths: Lspec of eq. (4), and the shading of pixels by every component of eq. (4) (section 3).

    L(x, w) = Le + Lspec + Ldir + Lind + Lcaust

Each pixel sample's camera ray is followed through delta (mirror / glass) events, the recursive
specular component Lspec, until it reaches a *shading point* on a non-delta surface; emission,
lights and the background seen on the way are added where they are met. At the shading point
``Ldir`` is next-event estimation (``nee``), ``Lind`` and ``Lcaust`` the gather of eq. (5)
(``gather``) or the ILV cache in its place. Which pass a contribution lands in follows Blender's
naming where the meaning coincides (``context.PASSES``): what is seen through a first reflection
goes to "specular", through a first refraction to "transmission".
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .. import materials as bsdf
from ..camera import generate_rays
from ..sampling import filter_table, grid_shape, sample_filter
from ..surface import Surface, concat_surfaces, empty_surface, subset_of, surface_at
from ..tracer import offset_origin
from . import differentials as raydiff
from .context import COMPONENTS, check_cancel, finite_samples
from .gather import gather_cells, indirect_gather
from .nee import direct_light

_TAG_NONE, _TAG_REFLECT, _TAG_REFRACT = 0, 1, 2
# A camera ray's first delta events are split rather than chosen: glass sends on both the reflected
# ray (weight F) and the refracted one (1 - F), so that a pixel of glass is not noisy for its few
# samples that happened to reflect (a bright light's highlight, the room behind the camera); later
# events choose one branch by F (their rays are far fewer than the pixels).
SPLIT_EVENTS = 1


@dataclass
class ShadingPoints:
    """Where the camera chain reached non-delta surfaces: the shading points of eq. (4)."""

    surface: Surface
    beta: np.ndarray     # (n, 3) throughput of the delta chain from the camera
    pixel: np.ndarray    # (n,) pixel index in the tile / request list
    sample: np.ndarray   # (n,) pixel-sample index
    tag: np.ndarray      # (n,) 0: seen directly, 1: through a reflection, 2: through a refraction


def camera_chain(ctx, st, o, d, pixel, sample, weight, out, rng, cancel, first=None, differentials=None):
    """Follow camera rays through delta events (Lspec) to their shading points.

    Adds emission, lights and background seen on the way to ``out`` (component ->
    (n_pixels, 3)) with per-ray ``weight``; returns the :class:`ShadingPoints`. ``first``, a dict,
    receives the camera rays' first hits (``t``, ``prim``).

    ``differentials`` (optional): ``f(indices) -> RayDifferentials`` of the camera rays
    (:func:`pixel_differentials`). With it, rays met by a mirror or glass carry their ray
    differentials along the chain, and the shading points they reach get ``surface.footprint``, the
    world width of their pixel's beam there (NaN for the points seen directly).
    """
    n = len(o)
    beta = np.ones((n, 3), np.float32)
    tag = np.zeros(n, np.int8)
    ngl = np.zeros(n, np.int32)
    ntr = np.zeros(n, np.int32)
    env = ctx.lights.environment  # camera rays and rays after delta events see it, whatever it is
    has_world = not env.is_black
    found = []
    depth = 0
    rd = None  # the chain's ray differentials (after the first delta event)
    while len(o):
        check_cancel(cancel)
        hits = ctx.tracer.intersect(o, d)
        if depth == 0 and first is not None:
            first["t"], first["prim"] = hits.t, hits.prim
        wbeta = beta * weight[:, None]
        le = ctx.lights.intersect(o, d, hits.t, camera_ray=depth == 0)
        _to_passes(out, pixel, tag, wbeta * le, "emission")
        miss = np.nonzero(~hits.hit)[0]
        if len(miss) and has_world:
            _to_passes(out, pixel[miss], tag[miss], wbeta[miss] * env.radiance(d[miss]), "environment")
        sel = np.nonzero(hits.hit)[0]
        if len(sel) == 0:
            break
        s = surface_at(ctx, o, d, hits, sel)
        tab, rows = s.lobes(ctx.materials)
        em = tab.emission[rows]
        if em.max() > 0:
            _to_passes(out, pixel[sel], tag[sel], wbeta[sel] * em, "emission")
        is_delta = tab.delta[rows]
        nl = np.nonzero(~is_delta)[0]
        if len(nl):
            g = sel[nl]
            sub = subset_of(s, nl)
            if differentials is not None:
                fp = (np.full(len(g), np.nan, np.float32) if rd is None
                      else raydiff.footprint(rd.subset(g), d[g], hits.t[g]).astype(np.float32))
                sub = replace(sub, footprint=fp)
            if depth:  # the bounces the chain took: what the point's own paths have left (Cycles' budget)
                sub = replace(sub, chain=np.stack([np.full(len(g), depth, np.int32), ngl[g], ntr[g]], axis=1))
            found.append(ShadingPoints(sub, beta[g], pixel[g], sample[g], tag[g]))
        dl = np.nonzero(is_delta)[0]
        if len(dl) == 0:
            break
        if depth < SPLIT_EVENTS:  # both branches, weighted by Fresnel (see SPLIT_EVENTS)
            rdir, rtint, tdir, ttint, fr = bsdf.delta_split(tab, rows[dl], s.ng_raw[dl], s.ns_raw[dl], d[sel[dl]])
            two = np.nonzero(fr < 1)[0]
            src = np.concatenate([np.arange(len(dl)), two])
            dirs = np.concatenate([rdir, tdir[two]])
            tint = np.concatenate([rtint * fr[:, None], ttint[two] * (1 - fr[two])[:, None]])
            refr = np.concatenate([np.zeros(len(dl), bool), np.ones(len(two), bool)])
        else:
            src = np.arange(len(dl))
            dirs, tint, refr = bsdf.delta_scatter(tab, rows[dl], s.ng_raw[dl], s.ns_raw[dl], d[sel[dl]],
                                                  rng.random(len(dl)).astype(np.float32))
        g = sel[dl[src]]  # the ray of each child (a split ray has two)
        if differentials is not None:
            eta = bsdf.ior_ratio(tab, rows[dl[src]], s.ng_raw[dl[src]], d[g])
            rd = raydiff.scatter(differentials(g) if rd is None else rd.subset(g), d[g], hits.t[g], dirs, refr, eta,
                                 s.ns_raw[dl[src]], s.ng_raw[dl[src]], ctx.scene.triangles, ctx.scene.normals,
                                 s.prim[dl[src]], s.bary[dl[src]])
        ngl_c = ngl[g] + ~refr
        ntr_c = ntr[g] + refr
        tag_c = np.where(tag[g] == _TAG_NONE, np.where(refr, _TAG_REFRACT, _TAG_REFLECT), tag[g]).astype(np.int8)
        ok = (ngl_c <= st.glossy_bounces) & (ntr_c <= st.transmission_bounces) & (depth < st.max_bounces)
        ok &= tint.max(axis=1) > 0
        keep = g[ok]
        if rd is not None:
            rd = rd.subset(np.nonzero(ok)[0])
        at = dl[src[ok]]
        o = offset_origin(s.p[at], s.ng_raw[at], dirs[ok])
        d = dirs[ok]
        beta = beta[keep] * tint[ok]
        pixel, sample, weight = pixel[keep], sample[keep], weight[keep]
        tag, ngl, ntr = tag_c[ok], ngl_c[ok], ntr_c[ok]
        depth += 1
    if not found:
        return ShadingPoints(empty_surface(), np.zeros((0, 3), np.float32), np.zeros(0, np.int64), np.zeros(0, np.int64),
                             np.zeros(0, np.int8))
    surf = concat_surfaces([f.surface for f in found], ctx.materials)
    sp = ShadingPoints(surf, np.concatenate([f.beta for f in found]), np.concatenate([f.pixel for f in found]),
                       np.concatenate([f.sample for f in found]), np.concatenate([f.tag for f in found]))
    return sp


_TAG_TARGET = {_TAG_REFLECT: "specular", _TAG_REFRACT: "transmission"}


def pixel_differentials(camera, fx, fy, o, d):
    """``camera_chain``'s ``differentials``: the ray differentials of the camera rays (o, d) through
    the continuous pixel positions (fx, fy), made only for the rays asked for (those a mirror or
    glass meets first)."""
    return lambda i: raydiff.camera_differentials(camera, fx[i], fy[i], o[i], d[i])


def _to_passes(out, pixel, tag, value, component):
    """Add ``value`` per ray to ``out``: its own component when seen directly, else the chain's pass."""
    npx = out[component].shape[0]
    for t in (_TAG_NONE, _TAG_REFLECT, _TAG_REFRACT):
        m = np.nonzero(tag == t)[0]
        if len(m) == 0:
            continue
        target = component if t == _TAG_NONE else _TAG_TARGET[t]
        for c in range(3):
            out[target][:, c] += np.bincount(pixel[m], weights=value[m, c], minlength=npx)[:npx]


def shade_pixels(ctx, st, camera, px, py, rng, cancel=None, indirect=None, weights=None, sample_xy=None):
    """Render pixels (integer arrays px, py) with the RT: every component of eq. (4) per pixel.

    Returns component -> (n, 3) float64 (the pixel-sample means; :func:`.render.render_image`
    stores them as float32). Ldir is :func:`.nee.direct_light` with ``st.light_samples`` samples,
    Lind and Lcaust the gather of eq. (5) unless ``indirect`` replaces it.

    ``sample_xy``, a dict, receives the continuous image positions ``x``, ``y`` (n * S) of the
    samples (pixel samples of a pixel are consecutive), their rays ``o``, ``d`` and first hits
    ``t``, ``prim``.

    ``indirect`` optionally replaces the gather: a callable
    ``indirect(surface, sample_index, rng, cancel) -> (Lind, Lcaust, W or None)`` (the ILV cache
    plugs in here); ``weights``, an (n,) array, then receives each pixel's W.
    """
    n = len(px)
    out = {c: np.zeros((n, 3), np.float64) for c in COMPONENTS}
    if n == 0:
        return out
    S = max(1, st.pixel_samples)
    table = filter_table(st.filter_width, st.filter_type)
    gx, gy = grid_shape(S)
    jx = np.tile(np.repeat(np.arange(gx), gy), n)
    jy = np.tile(np.tile(np.arange(gy), gx), n)
    ux = (jx + rng.random(n * S)) / gx
    uy = (jy + rng.random(n * S)) / gy
    pixel = np.repeat(np.arange(n), S)
    sample = np.tile(np.arange(S), n)
    fx = px[pixel] + 0.5 + sample_filter(table, ux)
    fy = py[pixel] + 0.5 + sample_filter(table, uy)
    o, d = generate_rays(camera, fx, fy)
    if sample_xy is not None:
        sample_xy["x"], sample_xy["y"], sample_xy["o"], sample_xy["d"] = fx, fy, o, d
    weight = np.full(n * S, 1.0 / S, np.float32)
    sp = camera_chain(ctx, st, o, d, pixel, sample, weight, out, rng, cancel, first=sample_xy,
                      differentials=pixel_differentials(camera, fx, fy, o, d))
    if len(sp.pixel):
        s = sp.surface
        w = sp.beta / S
        ldir = direct_light(ctx, s, rng, st.light_samples)
        check_cancel(cancel)
        if indirect is None:
            u1, u2 = gather_cells(st, sp.sample, S, rng)
            lind, lcaus = indirect_gather(ctx, st, s, u1, u2, rng, cancel)
        else:
            lind, lcaus, weight = indirect(s, sp.sample, rng, cancel)
            if weight is not None and weights is not None:
                # the ILV weight W of each pixel (section 4.4): mean over its shading points
                num = np.bincount(sp.pixel, weights=weight, minlength=n)[:n]
                den = np.bincount(sp.pixel, minlength=n)[:n]
                weights[:] = np.where(den > 0, num / np.maximum(den, 1), 1.0)
        photons = ctx.caustics_for(st) if hasattr(ctx, "caustics_for") else None
        # Lcaust from the caustic cache (the paths no longer carry it); with Diffuse Bounces 0 a
        # caustic's first bounce off the shading point is past the limit (Cycles shows none)
        if photons is not None and st.diffuse_bounces >= 1:
            lcaus = lcaus + photons.radiance(s)
        _to_passes(out, sp.pixel, sp.tag, w * ldir, "direct")
        _to_passes(out, sp.pixel, sp.tag, w * lind, "indirect")
        _to_passes(out, sp.pixel, sp.tag, w * lcaus, "caustics")
    for c in COMPONENTS:  # the pixels' sums: what got past the guards upstream (light seen directly)
        out[c] = finite_samples(ctx, out[c])
    return out
