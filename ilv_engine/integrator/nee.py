"""Ldir of eq. (4): next-event estimation, stratified samples on every light (section 3).

Point and spot lights (the common case) are sampled, evaluated against the BSDF and turned into
shadow rays in one compiled pass (``_nee_point_kernel``), their unblocked samples averaged in a
second (``_nee_accumulate_kernel``). Suns, area lights and emissive triangles go through
``LightSet.sample`` and the numpy BSDF (their only form: vectorized numpy is as fast there).

An image world (``ENV_LIGHT``) is estimated completely here: light samples from its importance map
and as many BSDF samples, each weighted by the power heuristic (Veach 1997) of the two strategies'
pdfs, both traced as shadow rays to infinity; so no path that leaves a non-delta vertex collects it
when it escapes (``paths``), and no escape needs a pdf. Its samples go through one compiled pass
as the point lights' (``_nee_environment_kernel``), the map's radiance through one lookup.
"""
from __future__ import annotations

import numpy as np

from .. import jit
from .. import materials as bsdf
from ..environment import cell_pdf, equirect_uv, sample_direction
from ..lights import ENV_LIGHT, point_light_params, point_sample_kernel
from ..materials import evaluate_kernel, pdf_kernel, sample_value_kernel
from ..sampling import dot, grid_shape
from ..scene import POINT, SPOT
from ..surface import Surface
from ..tracer import offset_distance, offset_origin
from .context import finite_samples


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
    return finite_samples(ctx, out)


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
    importance map and k stratified BSDF samples, combined by the power heuristic (equal counts:
    w = p_a^2 / (p_a^2 + p_b^2)); both kinds are shadow rays to infinity. Adds the two
    strategies' means over each point's weighted, unblocked samples to ``out``.

    One compiled pass (``_nee_environment_kernel``) samples, weighs and writes the shadow rays of
    the samples that can contribute, with their directions' texture coordinates; one lookup of
    the map gives their radiance (``Environment.radiance_at``), one ``occluded`` call their
    visibility, and ``_nee_accumulate_kernel`` the means."""
    n, k = len(s.p), gx * gy
    env = ctx.lights.environment
    mt, rows = s.lobes(ctx.materials)
    r = rng.random((5, n * k))  # the map's two numbers, then the BSDF's lobe choice and two numbers
    cap = 2 * n * k
    origin = np.empty((cap, 3), np.float32)
    sdir = np.empty((cap, 3), np.float32)
    val = np.empty((cap, 3), np.float32)
    uv = np.empty((cap, 2), np.float32)
    owner = np.empty(cap, np.int64)
    m = _nee_environment_kernel(s.p, s.ng, s.ns, s.wo, rows, r, gx, gy, *env.sampling_arrays(), mt.kd, mt.f0,
                                mt.spec_on, mt.alpha, mt.p_spec, origin, sdir, val, uv, owner)
    if m == 0:
        return
    val = val[:m] * env.radiance_at(uv[:m])
    origin, sdir, owner = origin[:m], sdir[:m], owner[:m]
    live = (val[:, 0] + val[:, 1] + val[:, 2]) > 0
    if not live.all():  # black parts of the map: no shadow rays (the order of the owners stays)
        origin, sdir, val, owner = origin[live], sdir[live], val[live], owner[live]
        if len(owner) == 0:
            return
    blocked = ctx.tracer.occluded(origin, sdir, np.full(len(owner), np.inf, np.float32))
    _nee_accumulate_kernel(out, owner, val, blocked, np.float32(1.0 / k))


@jit.kernel
def _nee_environment_kernel(p, ng, ns, wo, mat, r, gx, gy, marginal, cond, pdf_table, z_edges, rot, kd, f0, spec_on,
                            alpha, p_spec, origin, sdir, val, uv, owner):
    """Per point, its k light samples of the map (``sample_direction``) and its k BSDF samples
    (``sample_value_kernel``), each with f cos / pdf times its power-heuristic weight (the other
    strategy's pdf: ``pdf_kernel`` of the BSDF, ``cell_pdf`` of the map), without the
    radiance; the shadow rays (to infinity) and texture coordinates of those that can contribute
    are written compactly, a point's samples consecutive (``owner``: each one's point). Returns
    their count."""
    n = p.shape[0]
    k = gx * gy
    inv_gx, inv_gy = 1.0 / gx, 1.0 / gy
    m = 0
    for i in range(n):
        px, py, pz = p[i, 0], p[i, 1], p[i, 2]
        gnx, gny, gnz = ng[i, 0], ng[i, 1], ng[i, 2]
        nx, ny, nz = ns[i, 0], ns[i, 1], ns[i, 2]
        ox, oy, oz = wo[i, 0], wo[i, 1], wo[i, 2]
        mi = mat[i]
        eps = offset_distance(px, py, pz, gnx, gny, gnz)  # tracer.offset_origin (wi on ng's side)
        for strategy in range(2):
            for j in range(k):  # sample j of the point lies in the stratum (j // gy, j % gy)
                q = i * k + j
                jx = j // gy
                jy = j - jx * gy
                if strategy == 0:  # the map
                    dx, dy, dz, pl, tu, tv = sample_direction(marginal, cond, pdf_table, z_edges, rot,
                                                              (jx + r[0, q]) * inv_gx, (jy + r[1, q]) * inv_gy)
                    wx, wy, wz = np.float32(dx), np.float32(dy), np.float32(dz)
                    if not (gnx * wx + gny * wy + gnz * wz > 0 and pl > 0):
                        continue
                    fr, fg, fb = evaluate_kernel(kd, f0, spec_on, alpha, mi, nx, ny, nz, ox, oy, oz, wx, wy, wz)
                    if not (fr + fg + fb > 0):
                        continue
                    pb = pdf_kernel(spec_on, alpha, p_spec, mi, nx, ny, nz, ox, oy, oz, wx, wy, wz)
                    w = pl / (pl * pl + pb * pb)  # f Le w_l / p_l
                else:  # the BSDF
                    u1 = np.float32((jx + r[3, q]) * inv_gx)
                    u2 = np.float32((jy + r[4, q]) * inv_gy)
                    wx, wy, wz, fr, fg, fb, pb = sample_value_kernel(kd, f0, spec_on, alpha, p_spec, mi, nx, ny,
                                                                     nz, ox, oy, oz, r[2, q], u1, u2)
                    # ``sample_kernel``'s validity, and the side of the geometric normal
                    if not (pb > 1e-8 and nx * wx + ny * wy + nz * wz > 0 and gnx * wx + gny * wy + gnz * wz > 0
                            and fr + fg + fb > 0):
                        continue
                    tu, tv = equirect_uv(rot, np.float64(wx), np.float64(wy), np.float64(wz))
                    pl = cell_pdf(pdf_table, tu, tv)
                    w = pb / (pb * pb + pl * pl)  # (f cos / p_b) Le w_b
                origin[m, 0], origin[m, 1], origin[m, 2] = px + gnx * eps, py + gny * eps, pz + gnz * eps
                sdir[m, 0], sdir[m, 1], sdir[m, 2] = wx, wy, wz
                val[m, 0], val[m, 1], val[m, 2] = fr * w, fg * w, fb * w
                uv[m, 0], uv[m, 1] = tu, tv
                owner[m] = i
                m += 1
    return m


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
        eps = offset_distance(px, py, pz, gnx, gny, gnz)  # tracer.offset_origin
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
