"""The paper's ray tracer (RT): radiance split into the five components of equation (4).

    L(x, w) = Le + Lspec + Ldir + Lind + Lcaust

For each pixel sample a camera ray is followed through delta (mirror/glass)
events, the recursive specular component Lspec, until it reaches a *shading
point* on a non-delta surface. There:

* ``Le``     emission of the surface (and lights or background seen on the way),
* ``Ldir``   next-event estimation with stratified samples on every light,
* ``Lind``   the hemisphere gather of equation (5): M x N stratified cells, one ray
             per cell; each ray's radiance is estimated by a path continued with
             next-event estimation up to Cycles' bounce limits (so the sum converges
             to Cycles' multi-bounce result),
* ``Lcaust`` light that reaches the shading point through delta events only
             (a gather ray refracted/reflected by glass or mirrors into a light).

Next-event estimation is the only estimator of light arriving straight from
lights and emissive triangles at non-delta vertices; rays after delta events
(and camera rays) see emitters directly. The background is not sampled and is
gathered by rays that escape.

Which pass a contribution lands in follows Blender's naming where the meaning
coincides: see :data:`PASSES`.
"""
from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from . import jit
from . import materials as bsdf
from .camera import generate_rays
from .lights import LightSet, point_light_params, point_sample_kernel
from .materials import MaterialTable, evaluate_kernel, sample_kernel
from .scene import POINT, SPOT
from .sampling import dot, filter_table, grid_shape, normalize, sample_filter
from .settings import RenderSettings
from .tracer import Tracer, offset_origin

# component -> render pass name (Blender 5.0's standard names where the meaning coincides;
# compat.pass_name gives 4.x's short names)
PASSES = {
    "emission": "Emission",                   # Le seen directly (surfaces and lights)
    "environment": "Environment",             # background seen directly
    "direct": "Diffuse Direct",               # Ldir at shading points seen directly
    "indirect": "Diffuse Indirect",           # Lind at shading points seen directly
    "caustics": "Caustics",                   # Lcaust at shading points seen directly (no Blender equivalent)
    "specular": "Glossy Indirect",            # everything seen through a first mirror/glass reflection (Lspec)
    "transmission": "Transmission Indirect",  # everything seen through a first refraction (Lspec)
}
COMPONENTS = tuple(PASSES)
_TAG_NONE, _TAG_REFLECT, _TAG_REFRACT = 0, 1, 2


class Cancelled(Exception):
    """Raised inside the integrator when the caller asked to stop."""


@dataclass
class RenderContext:
    """Everything built once per scene and shared by every render of it."""

    scene: object
    tracer: Tracer
    materials: MaterialTable
    lights: LightSet
    tri_ng: np.ndarray          # (T, 3) unit geometric normals as stored

    @staticmethod
    def build(scene, tracer_threads=1):
        """``tracer_threads`` splits each ray batch; the F12 renderer already runs two tiles at once."""
        mt = MaterialTable.build(scene.materials)
        tris = scene.triangles.astype(np.float32)
        if len(tris):
            ng = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
            ng = normalize(ng).astype(np.float32)
        else:
            ng = np.zeros((0, 3), np.float32)
        return RenderContext(scene, Tracer(tris, threads=tracer_threads), mt, LightSet(scene, mt), ng)

    @property
    def plain_paths(self):
        """No delta material (mirror, glass): paths meet no caustic chains and no emitters after
        delta events, and ``continue_paths`` has a compiled form for them."""
        return not bool(self.materials.delta.any())


@dataclass
class Surface:
    """Surface interactions of a batch of rays that hit something."""

    p: np.ndarray       # (n, 3) positions
    ng: np.ndarray      # (n, 3) geometric normal, facing the incoming ray
    ns: np.ndarray      # (n, 3) shading normal, same side as ng
    ng_raw: np.ndarray  # stored orientation (glass uses it for inside/outside)
    ns_raw: np.ndarray
    mat: np.ndarray     # (n,) material index
    wo: np.ndarray      # (n, 3) direction back to the ray origin
    prim: np.ndarray = None  # (n,) triangle index


def surface_at(ctx: RenderContext, o, d, hits, sel=None):
    """Build :class:`Surface` for the rays ``sel`` (indices) that hit."""
    if sel is None:
        sel = np.nonzero(hits.hit)[0]
    if jit.enabled():
        k = len(sel)
        out = [np.empty((k, 3), np.float32) for _ in range(6)]
        prim = hits.prim[sel]
        _surface_kernel(o, d, hits.t, hits.u, hits.v, sel, prim, ctx.scene.normals, ctx.tri_ng, *out)
        p, ng, ns, ng_raw, ns_raw, wo = out
        return Surface(p, ng, ns, ng_raw, ns_raw, ctx.scene.material_index[prim], wo, prim)
    prim = hits.prim[sel]
    u, v = hits.u[sel], hits.v[sel]
    w = 1.0 - u - v
    dd = d[sel]
    p = o[sel] + dd * hits.t[sel, None]  # as precise as the barycentric point at the offsets used
    nc = ctx.scene.normals[prim]
    ns_raw = normalize(nc[:, 0] * w[:, None] + nc[:, 1] * u[:, None] + nc[:, 2] * v[:, None])
    ng_raw = ctx.tri_ng[prim]
    flip = np.where(dot(ng_raw, dd) > 0, -1.0, 1.0).astype(np.float32)[:, None]
    ng = ng_raw * flip
    ns = ns_raw * flip
    # keep the shading normal on the geometric side
    ns = np.where((dot(ns, ng) > 0)[:, None], ns, ng)
    return Surface(p.astype(np.float32), ng, ns.astype(np.float32), ng_raw, ns_raw.astype(np.float32),
                   ctx.scene.material_index[prim], -dd, prim)


@jit.kernel
def _surface_kernel(o, d, t, hu, hv, sel, prim, normals, tri_ng, p, ng, ns, ng_raw, ns_raw, wo):
    """``surface_at``'s arrays for the hits ``sel`` (triangles ``prim``), in float32."""
    one = np.float32(1.0)
    for j in range(sel.shape[0]):
        i = sel[j]
        f = prim[j]
        u, v = hu[i], hv[i]
        w = one - u - v
        dx, dy, dz = d[i, 0], d[i, 1], d[i, 2]
        ti = t[i]
        p[j, 0], p[j, 1], p[j, 2] = o[i, 0] + dx * ti, o[i, 1] + dy * ti, o[i, 2] + dz * ti
        sx = normals[f, 0, 0] * w + normals[f, 1, 0] * u + normals[f, 2, 0] * v
        sy = normals[f, 0, 1] * w + normals[f, 1, 1] * u + normals[f, 2, 1] * v
        sz = normals[f, 0, 2] * w + normals[f, 1, 2] * u + normals[f, 2, 2] * v
        sn = max(np.sqrt(sx * sx + sy * sy + sz * sz), np.float32(1e-30))
        sx, sy, sz = sx / sn, sy / sn, sz / sn
        gx, gy, gz = tri_ng[f, 0], tri_ng[f, 1], tri_ng[f, 2]
        ns_raw[j, 0], ns_raw[j, 1], ns_raw[j, 2] = sx, sy, sz
        ng_raw[j, 0], ng_raw[j, 1], ng_raw[j, 2] = gx, gy, gz
        flip = np.float32(-1.0) if gx * dx + gy * dy + gz * dz > 0 else one
        gx, gy, gz = gx * flip, gy * flip, gz * flip
        sx, sy, sz = sx * flip, sy * flip, sz * flip
        ng[j, 0], ng[j, 1], ng[j, 2] = gx, gy, gz
        if sx * gx + sy * gy + sz * gz > 0:  # keep the shading normal on the geometric side
            ns[j, 0], ns[j, 1], ns[j, 2] = sx, sy, sz
        else:
            ns[j, 0], ns[j, 1], ns[j, 2] = gx, gy, gz
        wo[j, 0], wo[j, 1], wo[j, 2] = -dx, -dy, -dz


# -- next-event estimation -------------------------------------------------------------------
def direct_light(ctx: RenderContext, s: Surface, rng, samples_per_light=1):
    """Ldir: stratified next-event estimation over every light. Returns (n, 3)."""
    n = len(s.p)
    out = np.zeros((n, 3), np.float32)
    if n == 0 or len(ctx.lights) == 0:
        return out
    gx, gy = grid_shape(samples_per_light)
    k = gx * gy
    compiled = jit.enabled()
    for light_id in ctx.lights.ids:
        if compiled and light_id >= 0 and int(ctx.lights.lights.kind[light_id]) in (POINT, SPOT):
            _direct_point_light_compiled(ctx, s, rng, light_id, gx, gy, out)
            continue
        # k stratified samples per point: (n*k) batch
        if k == 1:
            u1, u2 = rng.random(n).astype(np.float32), rng.random(n).astype(np.float32)
            rep = np.arange(n)
            p, ng, ns, wo, mat = s.p, s.ng, s.ns, s.wo, s.mat
        else:
            jx = np.tile(np.repeat(np.arange(gx), gy), n)
            jy = np.tile(np.tile(np.arange(gy), gx), n)
            u1 = ((jx + rng.random(n * k)) / gx).astype(np.float32)
            u2 = ((jy + rng.random(n * k)) / gy).astype(np.float32)
            rep = np.repeat(np.arange(n), k)
            p, ng, ns, wo, mat = (np.repeat(a, k, axis=0) for a in (s.p, s.ng, s.ns, s.wo, s.mat))
        wi, dist, contrib = ctx.lights.sample(light_id, s.p, u1, u2, per_point=k)
        # contributions are >= 0, so their sum is > 0 where any channel is (a column sum is much
        # faster than a reduction along the short axis)
        ok = (dot(ng, wi) > 0) & ((contrib[:, 0] + contrib[:, 1] + contrib[:, 2]) > 0)
        if ok.all():  # the common case (a point facing the light): no gathers
            idx, p_i, ng_i, wi_i, di = np.arange(len(ok)), p, ng, wi, dist
            val = bsdf.evaluate(ctx.materials, mat, ns, wo, wi) * contrib
        else:
            if not ok.any():
                continue
            idx = np.flatnonzero(ok)
            # row gathers with take (several times faster than fancy indexing of (n, 3) arrays)
            wi_i, p_i, ng_i = np.take(wi, idx, axis=0), np.take(p, idx, axis=0), np.take(ng, idx, axis=0)
            f = bsdf.evaluate(ctx.materials, mat[idx], np.take(ns, idx, axis=0), np.take(wo, idx, axis=0), wi_i)
            val = f * np.take(contrib, idx, axis=0)
            di = dist[idx]
        live = (val[:, 0] + val[:, 1] + val[:, 2]) > 0
        if not live.all():
            idx, val, wi_i, p_i, ng_i, di = idx[live], val[live], wi_i[live], p_i[live], ng_i[live], di[live]
        if len(idx) == 0:
            continue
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
    return out


def _direct_point_light_compiled(ctx, s, rng, light_id, gx, gy, out):
    """``direct_light``'s loop body for one point or spot light, in one compiled pass before the
    shadow rays and one after (the same random numbers, in the same order, as the numpy form)."""
    n, k = len(s.p), gx * gy
    r1, r2 = rng.random(n * k), rng.random(n * k)
    origin = np.empty((n * k, 3), np.float32)
    sdir = np.empty((n * k, 3), np.float32)
    tmax = np.empty(n * k, np.float32)
    val = np.empty((n * k, 3), np.float32)
    owner = np.empty(n * k, np.int64)
    mt = ctx.materials
    m = _nee_point_kernel(s.p, s.ng, s.ns, s.wo, s.mat, r1, r2, gx, gy, *point_light_params(ctx.lights, light_id),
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


# -- path continuation (the "further radiance" of each gather ray) ---------------------------
def continue_paths(ctx: RenderContext, st: RenderSettings, o, d, rng, cancel, diffuse_done=1, first_hit=None,
                   first_prim=None):
    """Radiance arriving along rays (o, d) that leave a non-delta vertex.

    Returns (indirect, caustic): light that met another non-delta surface on the
    way, and light reached through delta events only. ``diffuse_done`` counts the
    non-delta bounces already taken (1 for a gather ray). ``first_hit``, an (n,)
    array, receives the distance to the first surface (inf for misses); ``first_prim``
    its triangle (-1 for misses).
    """
    if jit.enabled() and ctx.plain_paths:
        return _continue_paths_compiled(ctx, st, o, d, rng, cancel, diffuse_done, first_hit, first_prim)
    n = len(o)
    ind = np.zeros((n, 3), np.float32)
    caus = np.zeros((n, 3), np.float32)
    idx = np.arange(n)
    beta = np.ones((n, 3), np.float32)
    nd = np.full(n, diffuse_done, np.int32)   # non-delta bounces taken
    ngl = np.zeros(n, np.int32)               # delta reflections
    ntr = np.zeros(n, np.int32)               # delta refractions
    prev_delta = np.zeros(n, bool)
    chain = np.ones(n, bool)                  # still only delta events since the shading point
    seen_delta = np.zeros(n, bool)            # ... and at least one (else it is not a caustic)
    world = ctx.scene.world.astype(np.float32)
    has_world = world.max() > 0
    has_lights = any(i >= 0 for i in ctx.lights.ids)
    depth = 0
    while len(idx):
        hits = _trace_bounce(ctx, o, d, depth, cancel, first_hit, first_prim)
        # emitters seen after delta events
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
        beta_s, pd_s = beta[sel], prev_delta[sel]
        emit = pd_s & ctx.materials.emissive[s.mat]
        if emit.any():
            e = np.nonzero(emit)[0]
            _accumulate(ind, caus, idx[sel[e]], beta_s[e] * ctx.materials.emission[s.mat[e]],
                        chain[sel[e]] & seen_delta[sel[e]])
        is_delta = ctx.materials.delta[s.mat]
        new_o, new_d, new_beta, new_keep = [], [], [], []
        # delta events
        dl = np.nonzero(is_delta)[0]
        if len(dl):
            dirs, tint, refr = bsdf.delta_scatter(ctx.materials, s.mat[dl], s.ng_raw[dl], s.ns_raw[dl],
                                                  d[sel[dl]], rng.random(len(dl)).astype(np.float32))
            g = sel[dl]
            ngl[g] += ~refr
            ntr[g] += refr
            ok = (ngl[g] <= st.glossy_bounces) & (ntr[g] <= st.transmission_bounces) & (depth < st.max_bounces)
            new_keep.append(g[ok])
            new_o.append(offset_origin(s.p[dl[ok]], s.ng_raw[dl[ok]], dirs[ok]))
            new_d.append(dirs[ok])
            new_beta.append(beta[g[ok]] * tint[ok])
            prev_delta[g] = True
            seen_delta[g] = True
        # non-delta vertices: NEE, then a BSDF bounce while the limits allow
        nl = np.nonzero(~is_delta)[0]
        if len(nl):
            g = sel[nl]
            chain[g] = False
            sn = subset_of(s, nl)
            can_nee = nd[g] <= st.diffuse_bounces
            if can_nee.any():
                ci = np.nonzero(can_nee)[0]
                ldir = direct_light(ctx, subset_of(sn, ci), rng, 1)
                ind[idx[g[ci]]] += beta[g[ci]] * ldir
            can_bounce = (nd[g] < st.diffuse_bounces) & (depth < st.max_bounces)
            bi = np.nonzero(can_bounce)[0]
            if len(bi):
                sb = subset_of(sn, bi)
                k = len(bi)
                wi, w, valid = bsdf.sample(ctx.materials, sb.mat, sb.ns, sb.wo, rng.random(k), rng.random(k),
                                           rng.random(k))
                valid &= dot(sb.ng, wi) > 0
                gb = g[bi]
                nb = beta[gb] * w
                # Russian roulette after two non-delta bounces
                q = np.where(nd[gb] >= 2, np.clip(nb.max(axis=1), 0.05, 1.0), 1.0)
                survive = valid & (rng.random(k) < q)
                nb = nb / q[:, None]
                nd[gb] += 1
                prev_delta[gb] = False
                new_keep.append(gb[survive])
                new_o.append(offset_origin(sb.p[survive], sb.ng[survive], wi[survive]))
                new_d.append(wi[survive])
                new_beta.append(nb[survive])
        if not new_keep:
            break
        keep = np.concatenate(new_keep)
        o = np.concatenate(new_o)
        d = np.concatenate(new_d)
        beta = np.concatenate(new_beta).astype(np.float32)
        idx, nd, ngl, ntr = idx[keep], nd[keep], ngl[keep], ntr[keep]
        prev_delta, chain, seen_delta = prev_delta[keep], chain[keep], seen_delta[keep]
        depth += 1
    return ind, caus


def _trace_bounce(ctx, o, d, depth, cancel, first_hit, first_prim):
    """One bounce's closest hits for ``continue_paths`` (both forms); the first bounce's distances
    and triangles go to ``first_hit`` / ``first_prim`` when given."""
    if cancel is not None and cancel():
        raise Cancelled()
    hits = ctx.tracer.intersect(o, d)
    if depth == 0 and first_hit is not None:
        first_hit[:] = hits.t
    if depth == 0 and first_prim is not None:
        first_prim[:] = hits.prim
    return hits


def _continue_paths_compiled(ctx, st, o, d, rng, cancel, diffuse_done, first_hit, first_prim):
    """``continue_paths`` where no material is a delta one (``RenderContext.plain_paths``): no caustic
    chains and no emitters met after delta events, so a bounce is next-event estimation
    (``direct_light``, compiled for point and spot lights) and one BSDF sample, which a kernel turns
    into the next rays. The random numbers are drawn as in the numpy form, in its order."""
    n = len(o)
    ind = np.zeros((n, 3), np.float32)
    caus = np.zeros((n, 3), np.float32)
    idx = np.arange(n)
    beta = np.ones((n, 3), np.float32)
    nd = np.full(n, diffuse_done, np.int32)
    world = ctx.scene.world.astype(np.float32)
    has_world = world.max() > 0
    mt = ctx.materials
    depth = 0
    while len(idx):
        hits = _trace_bounce(ctx, o, d, depth, cancel, first_hit, first_prim)
        miss = ~hits.hit
        if has_world and miss.any():
            m = np.nonzero(miss)[0]
            ind[idx[m]] += beta[m] * world
        sel = np.nonzero(hits.hit)[0]
        if len(sel) == 0:
            break
        s = surface_at(ctx, o, d, hits, sel)
        ci = np.nonzero(nd[sel] <= st.diffuse_bounces)[0]
        if len(ci):
            ldir = direct_light(ctx, subset_of(s, ci), rng, 1)
            ind[idx[sel[ci]]] += beta[sel[ci]] * ldir
        bi = np.nonzero((nd[sel] < st.diffuse_bounces) & (depth < st.max_bounces))[0]
        if len(bi) == 0:
            break
        k = len(bi)
        u_lobe, u1, u2, u_rr = rng.random(k), rng.random(k), rng.random(k), rng.random(k)
        gb = sel[bi]
        new_o = np.empty((k, 3), np.float32)
        new_d = np.empty((k, 3), np.float32)
        new_beta = np.empty((k, 3), np.float32)
        survive = np.empty(k, np.bool_)
        _bounce_kernel(s.p, s.ng, s.ns, s.wo, s.mat, bi, beta, gb, nd, u_lobe, u1, u2, u_rr, mt.kd, mt.f0,
                       mt.spec_on, mt.alpha, mt.p_spec, new_o, new_d, new_beta, survive)
        nd[gb] += 1
        keep = gb[survive]
        o, d, beta = new_o[survive], new_d[survive], new_beta[survive]
        idx, nd = idx[keep], nd[keep]
        depth += 1
    return ind, caus


@jit.kernel
def _bounce_kernel(p, ng, ns, wo, mat, bi, beta, gb, nd, u_lobe, u1, u2, u_rr, kd, f0, spec_on, alpha, p_spec,
                   new_o, new_d, new_beta, survive):
    """One BSDF sample at the surface points ``bi`` (paths ``gb``), Russian roulette after two
    non-delta bounces, and the next rays (offset off the surface on the side they leave to)."""
    for j in range(bi.shape[0]):
        i = bi[j]
        g = gb[j]
        ix, iy, iz, wr, wg, wb, valid = sample_kernel(kd, f0, spec_on, alpha, p_spec, mat[i], ns[i, 0], ns[i, 1],
                                                      ns[i, 2], wo[i, 0], wo[i, 1], wo[i, 2], u_lobe[j], u1[j], u2[j])
        gnx, gny, gnz = ng[i, 0], ng[i, 1], ng[i, 2]
        valid = valid and gnx * ix + gny * iy + gnz * iz > 0
        br, bg, bb = beta[g, 0] * wr, beta[g, 1] * wg, beta[g, 2] * wb
        q = 1.0
        if nd[g] >= 2:
            q = min(max(max(max(br, bg), bb), 0.05), 1.0)
        survive[j] = valid and u_rr[j] < q
        if not survive[j]:
            continue
        px, py, pz = p[i, 0], p[i, 1], p[i, 2]
        big = max(max(abs(px), abs(py)), abs(pz))
        eps = np.float32(1e-4) + np.float32(1e-5) * big  # tracer.offset_origin, to the side of wi
        new_o[j, 0], new_o[j, 1], new_o[j, 2] = px + gnx * eps, py + gny * eps, pz + gnz * eps
        new_d[j, 0], new_d[j, 1], new_d[j, 2] = ix, iy, iz
        inv = np.float32(1.0 / q)
        new_beta[j, 0], new_beta[j, 1], new_beta[j, 2] = br * inv, bg * inv, bb * inv


def _accumulate(ind, caus, rows, value, chain):
    """Add per-path ``value`` to caustic or indirect radiance (``rows`` are unique: one per live path)."""
    if chain.all():
        caus[rows] += value
    elif not chain.any():
        ind[rows] += value
    else:
        caus[rows[chain]] += value[chain]
        ind[rows[~chain]] += value[~chain]


def concat_surfaces(parts):
    """One :class:`Surface` of the interactions of ``parts`` (a non-empty list), in order."""
    return Surface(*(None if getattr(parts[0], f) is None else np.concatenate([getattr(q, f) for q in parts])
                     for f in Surface.__dataclass_fields__))


def subset_of(s: Surface, i):
    """The interactions ``i`` of ``s`` (``s`` itself when ``i`` selects all of them in order)."""
    if len(i) == len(s.p) and (len(i) == 0 or (i[0] == 0 and i[-1] == len(i) - 1)):
        return s
    return Surface(*(None if a is None else a[i] for a in (s.p, s.ng, s.ns, s.ng_raw, s.ns_raw, s.mat, s.wo, s.prim)))


# -- the hemisphere gather of equation (5) -----------------------------------------------------
def gather_cells(st: RenderSettings, sample_index, pixel_samples, rng):
    """Stratified (u1, u2) of the gather cells each shading point owns.

    The M x N cells of a pixel are dealt out to its pixel samples: sample s takes
    cells s, s + S, s + 2S, ... so every sample still spans the hemisphere.
    Returns (u1, u2) of shape (n, C).
    """
    M, N = st.gather_m, st.gather_n
    S = max(1, pixel_samples)
    C = max(1, (M * N) // S)
    cell = (sample_index[:, None] % S) + S * np.arange(C)[None, :]
    cell = cell % (M * N)
    j, k = np.divmod(cell, N)
    n = len(sample_index)
    u1 = (j + rng.random((n, C))) / M
    u2 = (k + rng.random((n, C))) / N
    return u1.astype(np.float32), u2.astype(np.float32)


def indirect_gather(ctx, st, s: Surface, u1, u2, rng, cancel):
    """Lind and Lcaust at shading points by the M x N gather: (n, 3) each, plus per-ray data.

    Returns (indirect, caustic, info) where info holds the gather rays' hit
    distances (for d_avg) and per-cell radiance (for the irradiance gradient).
    """
    n, C = u1.shape
    ind = np.zeros((n, 3), np.float32)
    caus = np.zeros((n, 3), np.float32)
    if n == 0:
        return ind, caus
    step = max(1, st.max_rays_per_batch // C)
    for a in range(0, n, step):
        b = min(n, a + step)
        rep = np.repeat(np.arange(a, b), C)
        sub = Surface(*(None if x is None else np.repeat(x[a:b], C, axis=0)
                        for x in (s.p, s.ng, s.ns, None, None, s.mat, s.wo)))
        wi, w, valid = bsdf.sample(ctx.materials, sub.mat, sub.ns, sub.wo, rng.random(len(rep)),
                                   u1[a:b].ravel(), u2[a:b].ravel())
        valid &= dot(sub.ng, wi) > 0
        vi = np.nonzero(valid)[0]
        li, lc = continue_paths(ctx, st, offset_origin(sub.p[vi], sub.ng[vi], wi[vi]), wi[vi], rng, cancel)
        wv = w[vi]
        rows = rep[vi] - a
        for c in range(3):
            ind[a:b, c] += np.bincount(rows, weights=wv[:, c] * li[:, c], minlength=b - a) / C
            caus[a:b, c] += np.bincount(rows, weights=wv[:, c] * lc[:, c], minlength=b - a) / C
    return ind, caus


# -- camera paths ------------------------------------------------------------------------------
@dataclass
class ShadingPoints:
    surface: Surface
    beta: np.ndarray     # (n, 3) throughput of the delta chain from the camera
    pixel: np.ndarray    # (n,) pixel index in the tile / request list
    sample: np.ndarray   # (n,) pixel-sample index
    tag: np.ndarray      # (n,) 0: seen directly, 1: through a reflection, 2: through a refraction


def camera_chain(ctx, st, o, d, pixel, sample, weight, out, rng, cancel, first=None):
    """Follow camera rays through delta events (Lspec) to their shading points.

    Adds emission, lights and background seen on the way to ``out`` (component ->
    (n_pixels, 3)) with per-ray ``weight``; returns the :class:`ShadingPoints`. ``first``, a dict,
    receives the camera rays' first hits (``t``, ``prim``).
    """
    n = len(o)
    beta = np.ones((n, 3), np.float32)
    tag = np.zeros(n, np.int8)
    ngl = np.zeros(n, np.int32)
    ntr = np.zeros(n, np.int32)
    world = ctx.scene.world.astype(np.float32)
    found = []
    depth = 0
    while len(o):
        if cancel is not None and cancel():
            raise Cancelled()
        hits = ctx.tracer.intersect(o, d)
        if depth == 0 and first is not None:
            first["t"], first["prim"] = hits.t, hits.prim
        wbeta = beta * weight[:, None]
        le = ctx.lights.intersect(o, d, hits.t, camera_ray=depth == 0)
        _to_passes(out, pixel, tag, wbeta * le, "emission")
        miss = np.nonzero(~hits.hit)[0]
        if len(miss) and world.max() > 0:
            _to_passes(out, pixel[miss], tag[miss], wbeta[miss] * world, "environment")
        sel = np.nonzero(hits.hit)[0]
        if len(sel) == 0:
            break
        s = surface_at(ctx, o, d, hits, sel)
        em = ctx.materials.emission[s.mat]
        if em.max() > 0:
            _to_passes(out, pixel[sel], tag[sel], wbeta[sel] * em, "emission")
        is_delta = ctx.materials.delta[s.mat]
        nl = np.nonzero(~is_delta)[0]
        if len(nl):
            g = sel[nl]
            found.append(ShadingPoints(subset_of(s, nl), beta[g], pixel[g], sample[g], tag[g]))
        dl = np.nonzero(is_delta)[0]
        if len(dl) == 0:
            break
        g = sel[dl]
        dirs, tint, refr = bsdf.delta_scatter(ctx.materials, s.mat[dl], s.ng_raw[dl], s.ns_raw[dl], d[g],
                                              rng.random(len(dl)).astype(np.float32))
        ngl[g] += ~refr
        ntr[g] += refr
        tag[g] = np.where(tag[g] == _TAG_NONE, np.where(refr, _TAG_REFRACT, _TAG_REFLECT), tag[g])
        ok = (ngl[g] <= st.glossy_bounces) & (ntr[g] <= st.transmission_bounces) & (depth < st.max_bounces)
        keep = g[ok]
        o = offset_origin(s.p[dl[ok]], s.ng_raw[dl[ok]], dirs[ok])
        d = dirs[ok]
        beta = beta[keep] * tint[ok]
        pixel, sample, tag, weight = pixel[keep], sample[keep], tag[keep], weight[keep]
        ngl, ntr = ngl[keep], ntr[keep]
        depth += 1
    if not found:
        empty = Surface(*(np.zeros((0, 3), np.float32) for _ in range(5)), np.zeros(0, np.int32),
                        np.zeros((0, 3), np.float32), np.zeros(0, np.int32))
        return ShadingPoints(empty, np.zeros((0, 3), np.float32), np.zeros(0, np.int64), np.zeros(0, np.int64),
                             np.zeros(0, np.int8))
    surf = concat_surfaces([f.surface for f in found])
    sp = ShadingPoints(surf, np.concatenate([f.beta for f in found]), np.concatenate([f.pixel for f in found]),
                       np.concatenate([f.sample for f in found]), np.concatenate([f.tag for f in found]))
    return sp


_TAG_TARGET = {_TAG_REFLECT: "specular", _TAG_REFRACT: "transmission"}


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
    """Render pixels (integer arrays px, py) with the RT. Returns component -> (n, 3) float32.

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
    sp = camera_chain(ctx, st, o, d, pixel, sample, weight, out, rng, cancel, first=sample_xy)
    if len(sp.pixel):
        s = sp.surface
        w = sp.beta / S
        ldir = direct_light(ctx, s, rng, st.light_samples)
        if cancel is not None and cancel():
            raise Cancelled()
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
        _to_passes(out, sp.pixel, sp.tag, w * ldir, "direct")
        _to_passes(out, sp.pixel, sp.tag, w * lind, "indirect")
        _to_passes(out, sp.pixel, sp.tag, w * lcaus, "caustics")
    return out


# -- whole images ------------------------------------------------------------------------------
@dataclass
class RenderResult:
    passes: dict                 # component -> (H, W, 3) float32
    stats: dict
    diagnostics: dict = field(default_factory=dict)  # name -> (H, W) float32 (not radiance)

    @property
    def combined(self):
        return sum(self.passes[c] for c in COMPONENTS).astype(np.float32)


def tiles(width, height, size):
    for y0 in range(0, height, size):
        for x0 in range(0, width, size):
            yield x0, y0, min(width, x0 + size), min(height, y0 + size)


def render_image(ctx: RenderContext, camera, st: RenderSettings, progress=None, cancel=None, indirect=None):
    """Render every pixel of ``camera`` in tiles over ``st.threads`` workers.

    ``progress(done, total)`` is called from the worker threads' side after each
    tile; ``cancel()`` returning True stops the render (raises :class:`Cancelled`).
    """
    W, H = camera.width, camera.height
    passes = {c: np.zeros((H, W, 3), np.float32) for c in COMPONENTS}
    tile_list = list(tiles(W, H, st.tile_size))
    rays_before = ctx.tracer.rays_traced
    t0 = time.perf_counter()
    done = [0]
    lock = threading.Lock()

    def work(i):
        x0, y0, x1, y1 = tile_list[i]
        yy, xx = np.mgrid[y0:y1, x0:x1]
        rng = np.random.default_rng([st.seed, i])
        res = shade_pixels(ctx, st, camera, xx.ravel(), yy.ravel(), rng, cancel, indirect)
        for c in COMPONENTS:
            passes[c][y0:y1, x0:x1] = res[c].reshape(y1 - y0, x1 - x0, 3)
        with lock:
            done[0] += 1
            if progress is not None:
                progress(done[0], len(tile_list))

    threads = max(1, st.threads)
    if threads == 1:
        for i in range(len(tile_list)):
            work(i)
    else:
        with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="ilv-tile") as pool:
            futures = [pool.submit(work, i) for i in range(len(tile_list))]
            try:
                for f in futures:
                    f.result()
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
    seconds = time.perf_counter() - t0
    stats = {"seconds": seconds, "rays": int(ctx.tracer.rays_traced - rays_before), "width": W, "height": H,
             "tiles": len(tile_list)}
    return RenderResult(passes, stats)
