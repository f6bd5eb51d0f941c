"""numpy forms of the integrator's compiled passes, kept as test oracles (issue 17: one form per pass).

Each function computes what the product's kernel computes, array at a time, drawing the same random
numbers in the same order, so a test can compare the two path by path (to float rounding: the
kernels sum in another order and partly in float32):

* :func:`surface_at`       ``ilv_engine.surface.surface_at``
* :func:`sample_point`     ``lights.point_sample_kernel`` (point and spot lights), k samples per point
* :func:`direct_light`     ``integrator.nee.direct_light`` with point lights through :func:`sample_point`
* :func:`fresnel_dielectric`, :func:`delta_scatter`  ``materials.delta_scatter``
* :func:`continue_paths`   ``integrator.paths.continue_paths`` (delta and non-delta vertices)
"""
from __future__ import annotations

import numpy as np

from ilv_engine import materials as bsdf
from ilv_engine.lights import INV_4PI, MESH_LIGHT, spot_attenuation
from ilv_engine.materials import _schlick
from ilv_engine.sampling import concentric_disk, dot, grid_shape, normalize, orthonormal_basis
from ilv_engine.scene import POINT, SPOT
from ilv_engine.surface import Surface, subset_of
from ilv_engine.tracer import offset_origin


def surface_at(ctx, o, d, hits, sel=None):
    """:class:`Surface` of the rays ``sel`` that hit (``surface.surface_at``)."""
    if sel is None:
        sel = np.nonzero(hits.hit)[0]
    prim = hits.prim[sel]
    u, v = hits.u[sel], hits.v[sel]
    w = 1.0 - u - v
    dd = d[sel]
    p = o[sel] + dd * hits.t[sel, None]
    nc = ctx.scene.normals[prim]
    ns_raw = normalize(nc[:, 0] * w[:, None] + nc[:, 1] * u[:, None] + nc[:, 2] * v[:, None])
    ng_raw = ctx.tri_ng[prim]
    flip = np.where(dot(ng_raw, dd) > 0, -1.0, 1.0).astype(np.float32)[:, None]
    ng = ng_raw * flip
    ns = ns_raw * flip
    ns = np.where((dot(ns, ng) > 0)[:, None], ns, ng)  # keep the shading normal on the geometric side
    return Surface(p.astype(np.float32), ng, ns.astype(np.float32), ng_raw, ns_raw.astype(np.float32),
                   ctx.scene.material_index[prim], -dd, prim)


def sample_point(lightset, light_id, p, u1, u2, k):
    """A point or spot light from points ``p`` (n, 3), with (u1, u2) k per point.

    Radius r > 0 with soft falloff: a disk of radius r facing each point, uniform in area
    (L cos_l A / t^2); without it a sphere, sampled uniformly in the cone it subtends;
    r = 0: a true point. What depends only on the point (the direction to the centre and
    the frame around it) is computed once per point and broadcast over its k samples, as
    (n, k) arrays. float32 throughout: the shadow rays are float32, and this runs for
    every light sample of every shaded point.
    """
    L = lightset.lights
    kind = int(L.kind[light_id])
    n = len(p)
    c = L.position[light_id].astype(np.float32)
    r = float(L.radius[light_id])
    one = np.float32(1.0)
    to_c = c[None, :] - np.asarray(p, np.float32)
    d2 = np.maximum(dot(to_c, to_c), np.float32(1e-12))
    d = np.sqrt(d2)
    axis = to_c / d[:, None]
    intensity = (L.power[light_id] * INV_4PI).astype(np.float32)
    radiance = lightset.radiance[light_id].astype(np.float32)
    u1, u2 = np.asarray(u1, np.float32).reshape(n, k), np.asarray(u2, np.float32).reshape(n, k)

    def frame(x, y, z):  # x t + y b + z axis for (n, k) coefficients: (n, k, 3)
        return x[..., None] * t_[:, None, :] + y[..., None] * b_[:, None, :] + z[..., None] * axis[:, None, :]

    if r > 0 and L.soft_falloff[light_id]:
        t_, b_ = orthonormal_basis(axis)
        x, y = concentric_disk(u1, u2)
        x, y = (x * r).astype(np.float32), (y * r).astype(np.float32)
        to_q = frame(x, y, np.broadcast_to(d[:, None], (n, k)))  # (c - p) + x t + y b
        t2 = np.maximum(np.einsum("nkc,nkc->nk", to_q, to_q), np.float32(1e-12))
        dist = np.sqrt(t2)
        wi = to_q / dist[..., None]
        cos_l = np.abs(np.einsum("nkc,nc->nk", wi, axis))
        contrib = radiance * (cos_l * np.float32(np.pi * r * r) / t2)[..., None]
        dist = dist * np.float32(1 - 1e-4)
    elif r > 0:
        cos_max = np.sqrt(one - np.minimum(np.float32(r * r) / d2, one))
        t_, b_ = orthonormal_basis(axis)
        # uniform in the cone cos(theta) >= cos_max around the axis (sampling.uniform_cone)
        cos_t = one - u1 * (one - cos_max)[:, None]
        sin_t = np.sqrt(np.clip(one - cos_t * cos_t, np.float32(0.0), one))
        phi = np.float32(2.0 * np.pi) * u2
        wi = frame(sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t)
        # distance to the sphere along wi (first intersection)
        bb = np.einsum("nkc,nc->nk", wi, to_c)
        disc = np.maximum(bb * bb - (d2 - np.float32(r * r))[:, None], np.float32(0.0))
        dist = np.maximum(bb - np.sqrt(disc), np.float32(1e-6))
        solid = (np.float32(2.0 * np.pi) * (one - cos_max))[:, None] * radiance[None, :]
        inside = d <= r
        if inside.any():  # inside the sphere: treat as a point light
            solid[inside] = intensity / d2[inside, None]
            wi[inside] = axis[inside, None, :]
            dist[inside] = d[inside, None]
        contrib = np.broadcast_to(solid[:, None, :], (n, k, 3))
    else:
        wi = np.broadcast_to(axis[:, None, :], (n, k, 3))
        dist = np.broadcast_to(d[:, None], (n, k))
        contrib = np.broadcast_to((intensity[None, :] / d2[:, None])[:, None, :], (n, k, 3))
    wi = np.ascontiguousarray(wi, np.float32).reshape(n * k, 3)
    dist = np.ascontiguousarray(dist, np.float32).reshape(n * k)
    contrib = np.ascontiguousarray(contrib, np.float32).reshape(n * k, 3)
    if kind == SPOT:
        cos_a = -dot(wi, np.broadcast_to(L.direction[light_id].astype(np.float32), wi.shape))
        contrib = (contrib * spot_attenuation(cos_a, L.spot_size[light_id], L.spot_blend[light_id])[:, None]
                   ).astype(np.float32)
    return wi, dist, contrib


def direct_light(ctx, s, rng, samples_per_light=1):
    """Ldir by next-event estimation over every light, all in numpy (``integrator.nee.direct_light``):
    point and spot lights sampled by ``sample_point`` instead of the compiled kernel, through the
    product's numpy driver of the other lights (the same random numbers, BSDF and shadow rays)."""
    from ilv_engine.integrator.nee import _sampled_light

    n = len(s.p)
    out = np.zeros((n, 3), np.float32)
    if n == 0 or len(ctx.lights) == 0:
        return out
    gx, gy = grid_shape(samples_per_light)

    def point(light_id, p, u1, u2, k):
        return sample_point(ctx.lights, light_id, p, u1, u2, k)

    for light_id in ctx.lights.ids:
        is_point = light_id != MESH_LIGHT and int(ctx.lights.lights.kind[light_id]) in (POINT, SPOT)
        _sampled_light(ctx, s, rng, light_id, gx, gy, out, sample=point if is_point else None)
    return out


def fresnel_dielectric(cos_i, eta):
    """Exact unpolarized Fresnel reflectance; ``eta`` = n_transmitted / n_incident. 1 under total internal reflection."""
    sin2_t = (1.0 - cos_i * cos_i) / (eta * eta)
    tir = sin2_t >= 1.0
    cos_t = np.sqrt(np.clip(1.0 - sin2_t, 0.0, 1.0))
    with np.errstate(invalid="ignore", divide="ignore"):  # 0/0 only under total internal reflection
        rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
        rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    f = 0.5 * (rs * rs + rp * rp)
    return np.where(tir, 1.0, f), cos_t


def delta_scatter(mt, mat, ng_raw, ns_raw, d, u):
    """Scatter rays ``d`` at delta materials. Returns (new_dir, tint, refracted).

    ``ng_raw``/``ns_raw`` are the stored (unflipped) normals: their side against
    ``d`` says whether the ray enters or leaves glass. One branch is chosen with
    probability equal to its Fresnel weight, so the tint carries no Fresnel factor.
    """
    entering = dot(ng_raw, d) < 0
    n = np.where(entering[:, None], ns_raw, -ns_raw)  # faces the incoming ray
    cos_i = np.clip(-dot(n, d), 0.0, 1.0)
    reflect_dir = d + 2.0 * cos_i[:, None] * n
    glass = mt.glass[mat]
    eta = np.where(entering, mt.ior[mat], 1.0 / mt.ior[mat])
    fr, cos_t = fresnel_dielectric(cos_i, eta)
    refract = glass & (u >= fr)
    refract_dir = d / eta[:, None] + (cos_i / eta - cos_t)[:, None] * n
    new_dir = np.where(refract[:, None], refract_dir, reflect_dir)
    tint = np.ones((len(mat), 3), np.float32)
    tint = np.where(refract[:, None], mt.tint[mat], tint)
    mirror = mt.mirror[mat]
    if mirror.any():
        tint[mirror] = _schlick(mt.tint[mat[mirror]], cos_i[mirror])
    return normalize(new_dir).astype(np.float32), tint.astype(np.float32), refract


def continue_paths(ctx, st, o, d, rng, cancel, diffuse_done=1, first_hit=None, first_prim=None):
    """``integrator.paths.continue_paths`` in numpy: (indirect, caustic) along rays (o, d) leaving
    a non-delta vertex, with the product's random numbers (per bounce: next-event estimation's, then
    u_lobe, u1, u2, u_rr over the scattering vertices in ray order; u_lobe is the Fresnel choice at
    delta vertices). ``cancel`` is not polled."""
    n = len(o)
    ind = np.zeros((n, 3), np.float32)
    caus = np.zeros((n, 3), np.float32)
    idx = np.arange(n)
    beta = np.ones((n, 3), np.float32)
    nd = np.full(n, diffuse_done, np.int32)
    ngl = np.zeros(n, np.int32)
    ntr = np.zeros(n, np.int32)
    prev_delta = np.zeros(n, bool)
    chain = np.ones(n, bool)
    seen_delta = np.zeros(n, bool)
    mt = ctx.materials
    world = ctx.scene.world.astype(np.float32)
    has_world = world.max() > 0
    has_lights = any(i >= 0 for i in ctx.lights.ids)
    depth = 0
    while len(idx):
        hits = ctx.tracer.intersect(o, d)
        if depth == 0 and first_hit is not None:
            first_hit[:] = hits.t
        if depth == 0 and first_prim is not None:
            first_prim[:] = hits.prim
        if has_lights and prev_delta.any():
            pd = np.nonzero(prev_delta)[0]
            le = ctx.lights.intersect(o[pd], d[pd], hits.t[pd]) * beta[pd]
            _accumulate(ind, caus, idx[pd], le, chain[pd] & seen_delta[pd])
        miss = ~hits.hit
        if has_world and miss.any():
            m = np.nonzero(miss)[0]
            _accumulate(ind, caus, idx[m], beta[m] * world, chain[m] & seen_delta[m])
        sel = np.nonzero(hits.hit)[0]
        if len(sel) == 0:
            break
        s = surface_at(ctx, o, d, hits, sel)
        emit = prev_delta[sel] & mt.emissive[s.mat]
        if emit.any():
            e = np.nonzero(emit)[0]
            _accumulate(ind, caus, idx[sel[e]], beta[sel[e]] * mt.emission[s.mat[e]], chain[sel[e]] & seen_delta[sel[e]])
        is_delta = mt.delta[s.mat]
        nd_s = nd[sel]
        ci = np.nonzero(~is_delta & (nd_s <= st.diffuse_bounces))[0]
        if len(ci):
            ind[idx[sel[ci]]] += beta[sel[ci]] * direct_light(ctx, subset_of(s, ci), rng, 1)
        go = np.nonzero(is_delta | ((nd_s < st.diffuse_bounces) & (depth < st.max_bounces)))[0]
        if len(go) == 0:
            break
        k = len(go)
        u_lobe, u1, u2, u_rr = rng.random(k), rng.random(k), rng.random(k), rng.random(k)
        gb = sel[go]
        new_o = np.zeros((k, 3), np.float32)
        new_d = np.zeros((k, 3), np.float32)
        new_beta = np.zeros((k, 3), np.float32)
        survive = np.zeros(k, bool)
        dmask = is_delta[go]
        dl = np.nonzero(dmask)[0]
        if len(dl):  # delta events
            g, i = gb[dl], go[dl]
            dirs, tint, refr = delta_scatter(mt, s.mat[i], s.ng_raw[i], s.ns_raw[i], d[g], u_lobe[dl])
            ngl[g] += ~refr
            ntr[g] += refr
            survive[dl] = (ngl[g] <= st.glossy_bounces) & (ntr[g] <= st.transmission_bounces) & (depth < st.max_bounces)
            new_o[dl] = offset_origin(s.p[i], s.ng_raw[i], dirs)
            new_d[dl] = dirs
            new_beta[dl] = beta[g] * tint
            prev_delta[g] = True
            seen_delta[g] = True
        bl = np.nonzero(~dmask)[0]
        if len(bl):  # non-delta vertices: a BSDF sample, Russian roulette after two non-delta bounces
            g = gb[bl]
            sb = subset_of(s, go[bl])
            wi, w, valid = bsdf.sample(mt, sb.mat, sb.ns, sb.wo, u_lobe[bl], u1[bl], u2[bl])
            valid &= dot(sb.ng, wi) > 0
            nb = beta[g] * w
            q = np.where(nd[g] >= 2, np.clip(nb.max(axis=1), 0.05, 1.0), 1.0)
            survive[bl] = valid & (u_rr[bl] < q)
            nd[g] += 1
            prev_delta[g] = False
            chain[g] = False
            new_o[bl] = offset_origin(sb.p, sb.ng, wi)
            new_d[bl] = wi
            new_beta[bl] = nb / q[:, None]
        keep = gb[survive]
        o, d, beta = new_o[survive], new_d[survive], new_beta[survive]
        idx, nd, ngl, ntr = idx[keep], nd[keep], ngl[keep], ntr[keep]
        prev_delta, chain, seen_delta = prev_delta[keep], chain[keep], seen_delta[keep]
        depth += 1
    return ind, caus


def _accumulate(ind, caus, rows, value, chain):
    caus[rows[chain]] += value[chain]
    ind[rows[~chain]] += value[~chain]
