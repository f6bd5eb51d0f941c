"""Ldir of eq. (4): next-event estimation, stratified samples on every light (section 3).

Point and spot lights (the common case) are sampled, evaluated against the BSDF and turned into
shadow rays in one compiled pass (``_nee_point_kernel``), their unblocked samples averaged in a
second (``_nee_accumulate_kernel``). Suns, area lights and emissive triangles go through
``LightSet.sample`` and the numpy BSDF (their only form: vectorized numpy is as fast there).

An image world (``ENV_LIGHT``) is estimated completely here: light samples from its importance map
and as many BSDF samples, each weighted by the power heuristic (Veach 1997) of the two strategies'
pdfs, both traced as shadow rays to infinity; so no path that leaves a non-delta vertex collects it
when it escapes (``paths``), and no escape needs a pdf.
"""
from __future__ import annotations

import numpy as np

from .. import jit
from .. import materials as bsdf
from ..lights import ENV_LIGHT, point_light_params, point_sample_kernel
from ..materials import evaluate_kernel
from ..sampling import dot, grid_shape
from ..scene import POINT, SPOT
from ..surface import Surface
from ..tracer import offset_origin


def direct_light(ctx, s: Surface, rng, samples_per_light=1):
    """Ldir at the interactions ``s``: next-event estimation over every light with
    ``samples_per_light`` stratified samples each (their mean). Returns (n, 3) float32.

    Per light, the random numbers are two arrays of n * k (the k samples of a point consecutive,
    sample j in the stratum (j // gy, j % gy) of the gx x gy grid), whatever the light's kind.
    """
    n = len(s.p)
    out = np.zeros((n, 3), np.float32)
    if n == 0 or len(ctx.lights) == 0:
        return out
    gx, gy = grid_shape(samples_per_light)
    for light_id in ctx.lights.ids:
        if light_id == ENV_LIGHT:
            _environment_light(ctx, s, rng, gx, gy, out)
        elif light_id >= 0 and int(ctx.lights.lights.kind[light_id]) in (POINT, SPOT):
            _point_light(ctx, s, rng, light_id, gx, gy, out)
        else:
            _sampled_light(ctx, s, rng, light_id, gx, gy, out)
    return out


def _sampled_light(ctx, s, rng, light_id, gx, gy, out, sample=None):
    """``direct_light`` for a sun, an area light or the emissive triangles (``LightSet.sample``):
    adds the mean of each point's k = gx * gy unblocked samples to ``out``. ``sample(light_id, p,
    u1, u2, k) -> (wi, dist, contrib)`` replaces ``LightSet.sample`` (the tests' numpy oracle of
    the point-light kernel goes through here)."""
    n, k = len(s.p), gx * gy
    mt, rows = s.lobes(ctx.materials)
    # k stratified samples per point: an (n*k) batch
    u1, u2 = _strata(rng, n, gx, gy)
    rep, (p, ng, ns, wo, mat) = _per_sample(n, k, (s.p, s.ng, s.ns, s.wo, rows))
    if sample is None:
        wi, dist, contrib = ctx.lights.sample(light_id, s.p, u1, u2, per_point=k)
    else:
        wi, dist, contrib = sample(light_id, s.p, u1, u2, k)
    # contributions are >= 0, so their sum is > 0 where any channel is (a column sum is much
    # faster than a reduction along the short axis)
    ok = (dot(ng, wi) > 0) & ((contrib[:, 0] + contrib[:, 1] + contrib[:, 2]) > 0)
    if ok.all():  # the common case (a point facing the light): no gathers
        idx, p_i, ng_i, wi_i, di = np.arange(len(ok)), p, ng, wi, dist
        val = bsdf.evaluate(mt, mat, ns, wo, wi) * contrib
    else:
        if not ok.any():
            return
        idx = np.flatnonzero(ok)
        # row gathers with take (several times faster than fancy indexing of (n, 3) arrays)
        wi_i, p_i, ng_i = np.take(wi, idx, axis=0), np.take(p, idx, axis=0), np.take(ng, idx, axis=0)
        f = bsdf.evaluate(mt, mat[idx], np.take(ns, idx, axis=0), np.take(wo, idx, axis=0), wi_i)
        val = f * np.take(contrib, idx, axis=0)
        di = dist[idx]
    live = (val[:, 0] + val[:, 1] + val[:, 2]) > 0
    if not live.all():
        idx, val, wi_i, p_i, ng_i, di = idx[live], val[live], wi_i[live], p_i[live], ng_i[live], di[live]
    if len(idx) == 0:
        return
    origin = offset_origin(p_i, ng_i, wi_i)
    # aim from the offset origin at the sampled light point, so an emissive triangle
    # close to the surface does not shadow its own sample
    finite = np.isfinite(di)
    if finite.all():
        seg = p_i + wi_i * di[:, None] - origin
        seg_len = np.sqrt(dot(seg, seg))
        sdir = seg / np.maximum(seg_len, np.float32(1e-30))[:, None]
        tmax = seg_len * np.float32(1 - 1e-4)
    else:
        target = p_i + wi_i * np.where(finite, di, 0.0)[:, None]
        seg = target - origin
        seg_len = np.sqrt(dot(seg, seg))
        sdir = np.where(finite[:, None], seg / np.maximum(seg_len, 1e-30)[:, None], wi_i)
        tmax = np.where(finite, seg_len * (1 - 1e-4), np.inf)
    blocked = ctx.tracer.occluded(origin, sdir.astype(np.float32), tmax)
    val[blocked] = 0.0
    if k == 1:
        out[idx] += val
    elif len(idx) == n * k:  # every sample traced: the k of each point are consecutive
        out += val.reshape(n, k, 3).sum(axis=1) * np.float32(1.0 / k)
    else:
        for c in range(3):
            out[:, c] += np.bincount(rep[idx], weights=val[:, c], minlength=n)[:n] / k


def _strata(rng, n, gx, gy):
    """Two arrays of n * k numbers (k = gx * gy), float32: sample j of a point in the stratum
    (j // gy, j % gy) of the gx x gy grid (the k samples of a point consecutive)."""
    if gx * gy == 1:
        return rng.random(n).astype(np.float32), rng.random(n).astype(np.float32)
    jx = np.tile(np.repeat(np.arange(gx), gy), n)
    jy = np.tile(np.tile(np.arange(gy), gx), n)
    u1 = ((jx + rng.random(n * gx * gy)) / gx).astype(np.float32)
    u2 = ((jy + rng.random(n * gx * gy)) / gy).astype(np.float32)
    return u1, u2


def _per_sample(n, k, arrays):
    """(the point of each of the n * k samples, ``arrays`` repeated k times each row)."""
    if k == 1:
        return np.arange(n), tuple(arrays)
    return np.repeat(np.arange(n), k), tuple(np.repeat(a, k, axis=0) for a in arrays)


def _environment_light(ctx, s, rng, gx, gy, out):
    """``direct_light`` for an image world: per point k = gx * gy stratified samples of its
    importance map and k stratified BSDF samples (``materials.sample``), combined by the power
    heuristic (equal counts: w = p_a^2 / (p_a^2 + p_b^2)); both kinds are shadow rays to infinity.
    Adds the two strategies' means over each point's weighted, unblocked samples to ``out``."""
    n, k = len(s.p), gx * gy
    env = ctx.lights.environment
    mt, rows = s.lobes(ctx.materials)
    rep, (p, ng, ns, wo, mat) = _per_sample(n, k, (s.p, s.ng, s.ns, s.wo, rows))
    # the light strategy
    u1, u2 = _strata(rng, n, gx, gy)
    wi_l, _, le_l, pdf_l = ctx.lights.sample_environment(u1, u2)
    il = np.flatnonzero((dot(ng, wi_l) > 0) & (pdf_l > 0))
    wi_l = wi_l[il]
    f = bsdf.evaluate(mt, mat[il], ns[il], wo[il], wi_l)
    pb = bsdf.pdf(mt, mat[il], ns[il], wo[il], wi_l).astype(np.float64)
    pl = pdf_l[il].astype(np.float64)
    val_l = f * le_l[il] * (pl / (pl * pl + pb * pb)).astype(np.float32)[:, None]  # f Le w_l / p_l
    # the BSDF strategy
    v1, v2 = _strata(rng, n, gx, gy)
    wi_b, weight, valid = bsdf.sample(mt, mat, ns, wo, rng.random(n * k), v1, v2)
    ib = np.flatnonzero(valid & (dot(ng, wi_b) > 0))
    wi_b = wi_b[ib]
    pb = bsdf.pdf(mt, mat[ib], ns[ib], wo[ib], wi_b).astype(np.float64)
    pl = env.pdf(wi_b).astype(np.float64)
    val_b = weight[ib] * env.radiance(wi_b) * (pb * pb / (pb * pb + pl * pl)).astype(np.float32)[:, None]
    # both through shadow rays to infinity
    idx = np.concatenate([il, ib])
    wi = np.concatenate([wi_l, wi_b])
    val = np.concatenate([val_l, val_b]).astype(np.float32)
    live = np.flatnonzero((val[:, 0] + val[:, 1] + val[:, 2]) > 0)
    if len(live) == 0:
        return
    idx, wi, val = idx[live], wi[live], val[live]
    origin = offset_origin(p[idx], ng[idx], wi)
    blocked = ctx.tracer.occluded(origin, wi, np.full(len(idx), np.inf, np.float32))
    val[blocked] = 0.0
    for c in range(3):
        out[:, c] += np.bincount(rep[idx], weights=val[:, c], minlength=n)[:n] / k


def _point_light(ctx, s, rng, light_id, gx, gy, out):
    """``direct_light`` for one point or spot light, in one compiled pass before the shadow rays
    and one after."""
    n, k = len(s.p), gx * gy
    r1, r2 = rng.random(n * k), rng.random(n * k)
    origin = np.empty((n * k, 3), np.float32)
    sdir = np.empty((n * k, 3), np.float32)
    tmax = np.empty(n * k, np.float32)
    val = np.empty((n * k, 3), np.float32)
    owner = np.empty(n * k, np.int64)
    mt, rows = s.lobes(ctx.materials)
    m = _nee_point_kernel(s.p, s.ng, s.ns, s.wo, rows, r1, r2, gx, gy, *point_light_params(ctx.lights, light_id),
                          mt.kd, mt.f0, mt.spec_on, mt.alpha, origin, sdir, tmax, val, owner)
    if m == 0:
        return
    blocked = ctx.tracer.occluded(origin[:m], sdir[:m], tmax[:m])
    _nee_accumulate_kernel(out, owner[:m], val[:m], blocked, np.float32(1.0 / k))


@jit.kernel
def _nee_point_kernel(p, ng, ns, wo, mat, r1, r2, gx, gy, c, r, soft, spot, direction, spot_size, spot_blend,
                      intensity, radiance, kd, f0, spec_on, alpha, origin, sdir, tmax, val, owner):
    """Light samples, BSDF values and shadow rays of the samples that can contribute (written
    compactly; ``owner``: each one's point). Returns their count."""
    n = p.shape[0]
    k = gx * gy
    inv_gx, inv_gy = 1.0 / gx, 1.0 / gy
    m = 0
    for i in range(n):
        px, py, pz = p[i, 0], p[i, 1], p[i, 2]
        gnx, gny, gnz = ng[i, 0], ng[i, 1], ng[i, 2]
        big = max(max(abs(px), abs(py)), abs(pz))
        eps = np.float32(1e-4) + np.float32(1e-5) * big  # tracer.offset_origin
        for j in range(k):  # sample j of the point lies in the stratum (j // gy, j % gy)
            q = i * k + j
            jx = j // gy
            u1 = np.float32((jx + r1[q]) * inv_gx)
            u2 = np.float32((j - jx * gy + r2[q]) * inv_gy)
            wx, wy, wz, dist, cr, cg, cb = point_sample_kernel(px, py, pz, u1, u2, c, r, soft, spot, direction,
                                                               spot_size, spot_blend, intensity, radiance)
            if not (gnx * wx + gny * wy + gnz * wz > 0 and cr + cg + cb > 0):
                continue
            fr, fg, fb = evaluate_kernel(kd, f0, spec_on, alpha, mat[i], ns[i, 0], ns[i, 1], ns[i, 2],
                                         wo[i, 0], wo[i, 1], wo[i, 2], wx, wy, wz)
            vr, vg, vb = fr * cr, fg * cg, fb * cb
            if not (vr + vg + vb > 0):
                continue
            ox, oy, oz = px + gnx * eps, py + gny * eps, pz + gnz * eps  # the side of wi: ng . wi > 0
            # aim at the sampled light point from the offset origin
            sx, sy, sz = px + wx * dist - ox, py + wy * dist - oy, pz + wz * dist - oz
            sl = np.sqrt(sx * sx + sy * sy + sz * sz)
            inv = np.float32(1.0) / max(sl, np.float32(1e-30))
            origin[m, 0], origin[m, 1], origin[m, 2] = ox, oy, oz
            sdir[m, 0], sdir[m, 1], sdir[m, 2] = sx * inv, sy * inv, sz * inv
            tmax[m] = sl * np.float32(1 - 1e-4)
            val[m, 0], val[m, 1], val[m, 2] = vr, vg, vb
            owner[m] = i
            m += 1
    return m


@jit.kernel
def _nee_accumulate_kernel(out, owner, val, blocked, inv_k):
    """out[point] += the mean of its unblocked samples' values (samples of a point are consecutive)."""
    i0 = -1
    r, g, b = np.float32(0.0), np.float32(0.0), np.float32(0.0)
    for q in range(owner.shape[0]):
        i = owner[q]
        if i != i0:
            if i0 >= 0:
                out[i0, 0] += r * inv_k
                out[i0, 1] += g * inv_k
                out[i0, 2] += b * inv_k
            i0 = i
            r, g, b = np.float32(0.0), np.float32(0.0), np.float32(0.0)
        if not blocked[q]:
            r += val[q, 0]
            g += val[q, 1]
            b += val[q, 2]
    if i0 >= 0:
        out[i0, 0] += r * inv_k
        out[i0, 1] += g * inv_k
        out[i0, 2] += b * inv_k
