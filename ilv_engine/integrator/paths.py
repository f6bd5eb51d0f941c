"""Path continuation: the radiance a gather ray of eq. (5) brings back (section 3, Lind and Lcaust of eq. 4).

A ray leaving a non-delta vertex is followed bounce by bounce, all paths of a batch together, up to
Cycles' bounce limits (diffuse, glossy, transmission, total), so the gather converges to Cycles'
multi-bounce result. The limits count the whole path as Cycles does (its ``path_state_next``: a
vertex reached after more bounces of a kind than the limit allows gives emission only): a path
from a point the camera saw through mirrors or glass starts with the bounces its camera chain took
(``chain``), so light seen through many glass spheres is not brighter than Cycles' (Sphere Flake
3's spheres were 3-7 % brighter, its image 1.9 %). At each non-delta vertex next-event estimation (:func:`.nee.direct_light`) adds
the light arriving straight from the lights, then one BSDF sample (Russian roulette after two
non-delta bounces) makes the next ray; at a delta vertex (mirror, glass) the ray is reflected or
refracted. Emitters and lights are seen by rays only after delta events (elsewhere next-event
estimation covers them); so is an image world (a light of ``LightSet``), while a constant world,
which is no light, is collected by every ray that escapes (``Environment.radiance`` either way).
Light reached through delta events only (a light seen through glass or in a mirror) is the caustic
component Lcaust. Where the scene has a caustic cache (``ctx.caustics_for``: photons from the lights
through the mirrors and glass), paths no longer count lights and emitters they reach after delta
events (the photons carry that light): each non-delta vertex adds the cache's Lcaust instead
(``CausticCache.secondary``), so no light is counted twice. Light from the world through glass
stays with the paths (no photons leave the world).

One compiled kernel (``_bounce_kernel``) makes every path's next ray, at delta and non-delta
vertices alike, so one form serves every scene.
"""
from __future__ import annotations

import numpy as np

from .. import jit
from ..materials import delta_scatter_helper, sample_kernel
from ..settings import RenderSettings
from ..surface import subset_of, surface_at
from ..tracer import offset_distance
from .context import check_cancel, finite_samples
from .nee import direct_light


def continue_paths(ctx, st: RenderSettings, o, d, rng, cancel, diffuse_done=1, first_hit=None, first_prim=None,
                   chain=None, by_bounce=None):
    """Radiance arriving along rays (o, d) that leave a non-delta vertex.

    Returns (indirect, caustic), (n, 3) float32 each: light that met another non-delta surface on
    the way, and light reached through delta events only. ``diffuse_done`` counts the non-delta
    bounces already taken (1 for a gather ray). ``first_hit``, an (n,) array, receives the
    distance to the first surface (inf for misses); ``first_prim`` its triangle (-1 for misses).
    ``chain`` (optional, (n, 3)): the bounces (all, glossy, transmission) the camera path took
    before the vertex the rays leave (``Surface.chain``); a ray whose path has no bounce left
    brings back nothing. ``by_bounce`` (optional, (n, J) float32, zeros) receives the luminance of
    each ray's indirect light by the bounces its path had taken where the light joined it (column
    j - 1: j bounces, the last column j >= J): what a path with fewer bounces left would lose
    (the ILV records' ``budget``).

    Per bounce the random numbers are next-event estimation's, then four arrays (lobe or Fresnel
    choice, u1, u2, roulette) over the vertices that scatter (delta ones and non-delta ones within
    the limits), in the order of the rays.
    """
    n = len(o)
    ind = np.zeros((n, 3), np.float32)
    caus = np.zeros((n, 3), np.float32)
    idx = np.arange(n)                        # the path of each ray of the batch
    beta = np.ones((n, 3), np.float32)        # throughput
    nd = np.full(n, diffuse_done, np.int32)   # non-delta bounces taken
    nb = np.full(n, diffuse_done, np.int32)   # bounces taken, of every kind (Cycles' total)
    ngl = np.zeros(n, np.int32)               # delta reflections
    ntr = np.zeros(n, np.int32)               # delta refractions
    if chain is not None and len(chain):
        chain = np.asarray(chain, np.int32)
        nb, ngl, ntr = nb + chain[:, 0], chain[:, 1].copy(), chain[:, 2].copy()
    # a ray with no bounce left (Max Bounces 0 too) would reach a vertex that gives emission only,
    # which next-event estimation had: it is not traced (its first hit stays inf / -1)
    live = np.nonzero((nb <= st.max_bounces) & (ngl <= st.glossy_bounces) & (ntr <= st.transmission_bounces))[0]
    if len(live) < n:
        idx, o, d, beta = live, o[live], d[live], beta[live]
        nd, nb, ngl, ntr = nd[live], nb[live], ngl[live], ntr[live]
        for out, none in ((first_hit, np.inf), (first_prim, -1)):
            if out is not None:
                out[:] = none
    prev_delta = np.zeros(len(idx), np.bool_)  # the ray leaves a delta vertex
    only_delta = np.ones(len(idx), np.bool_)   # still only delta events since the shading point
    seen_delta = np.zeros(len(idx), np.bool_)  # ... and at least one (else it is not a caustic)
    env = ctx.lights.environment
    has_world = not env.is_black
    world_after_delta_only = ctx.lights.samples_environment  # next-event estimation covers the rest
    photons = ctx.caustics_for(st) if hasattr(ctx, "caustics_for") else None
    # lights seen after delta events: the photons' where the cache is (see the module docstring)
    has_lights = photons is None and any(i >= 0 for i in ctx.lights.ids)
    emitters_after_delta = photons is None
    depth = 0
    while len(idx):
        hits = _trace_bounce(ctx, o, d, depth, cancel, first_hit, first_prim, idx)
        if has_lights and prev_delta.any():  # lights seen after delta events
            pd = np.nonzero(prev_delta)[0]
            le = ctx.lights.intersect(o[pd], d[pd], hits.t[pd]) * beta[pd]
            _accumulate(ind, caus, idx[pd], le, only_delta[pd] & seen_delta[pd])
        if has_world:
            m = np.nonzero(~hits.hit & prev_delta if world_after_delta_only else ~hits.hit)[0]
            if len(m):
                v = beta[m] * env.radiance(d[m])
                _accumulate(ind, caus, idx[m], v, only_delta[m] & seen_delta[m])
                _tally(by_bounce, idx[m], nb[m], v, ~(only_delta[m] & seen_delta[m]))
        sel = np.nonzero(hits.hit)[0]
        if len(sel) == 0:
            break
        s = surface_at(ctx, o, d, hits, sel)
        mt, rows = s.lobes(ctx.materials)
        pd_s = prev_delta[sel]
        if emitters_after_delta and pd_s.any():  # emissive surfaces seen after delta events
            e = np.nonzero(pd_s & mt.emissive[rows])[0]
            if len(e):
                g = sel[e]
                v = beta[g] * mt.emission[rows[e]]
                _accumulate(ind, caus, idx[g], v, only_delta[g] & seen_delta[g])
                _tally(by_bounce, idx[g], nb[g], v, ~(only_delta[g] & seen_delta[g]))
        is_delta = mt.delta[rows]
        nd_s = nd[sel]
        ci = np.nonzero(~is_delta & (nd_s <= st.diffuse_bounces))[0]
        if len(ci):
            g = sel[ci]
            sub = subset_of(s, ci)
            v = beta[g] * direct_light(ctx, sub, rng, 1)
            if photons is not None:  # a caustic's first delta vertex must be within the limits too
                c = np.nonzero((nd_s[ci] < st.diffuse_bounces) & (nb[g] < st.max_bounces))[0]
                if len(c):
                    v[c] += beta[g[c]] * photons.secondary(subset_of(sub, c))
            ind[idx[g]] += v
            _tally(by_bounce, idx[g], nb[g], v)
        go = np.nonzero(is_delta | ((nd_s < st.diffuse_bounces) & (nb[sel] < st.max_bounces)))[0]
        if len(go) == 0:
            break
        k = len(go)
        u_lobe, u1, u2, u_rr = rng.random(k), rng.random(k), rng.random(k), rng.random(k)
        gb = sel[go]
        new_o = np.empty((k, 3), np.float32)
        new_d = np.empty((k, 3), np.float32)
        new_beta = np.empty((k, 3), np.float32)
        survive = np.empty(k, np.bool_)
        _bounce_kernel(s.p, s.ng, s.ns, s.ng_raw, s.ns_raw, s.wo, rows, d, go, gb, beta, nd, nb, ngl, ntr,
                       prev_delta, only_delta, seen_delta, u_lobe, u1, u2, u_rr, mt.kd, mt.f0, mt.spec_on, mt.alpha,
                       mt.p_spec, mt.delta, mt.glass, mt.mirror, mt.ior, mt.tint, st.glossy_bounces,
                       st.transmission_bounces, st.max_bounces, new_o, new_d, new_beta, survive)
        keep = gb[survive]
        o, d, beta = new_o[survive], new_d[survive], new_beta[survive]
        idx, nd, nb, ngl, ntr = idx[keep], nd[keep], nb[keep], ngl[keep], ntr[keep]
        prev_delta, only_delta, seen_delta = prev_delta[keep], only_delta[keep], seen_delta[keep]
        depth += 1
    return finite_samples(ctx, ind), finite_samples(ctx, caus)


def _trace_bounce(ctx, o, d, depth, cancel, first_hit, first_prim, idx):
    """One bounce's closest hits; the first bounce's distances and triangles go to ``first_hit`` /
    ``first_prim`` (at the rays ``idx``) when given."""
    check_cancel(cancel)
    hits = ctx.tracer.intersect(o, d)
    if depth == 0 and first_hit is not None:
        first_hit[idx] = hits.t
    if depth == 0 and first_prim is not None:
        first_prim[idx] = hits.prim
    return hits


@jit.kernel
def _bounce_kernel(p, ng, ns, ng_raw, ns_raw, wo, mat, d, go, gb, beta, nd, nb, ngl, ntr, prev_delta, chain,
                   seen_delta, u_lobe, u1, u2, u_rr, kd, f0, spec_on, alpha, p_spec, delta, glass, mirror, ior, tint,
                   max_glossy, max_transmission, max_bounces, new_o, new_d, new_beta, survive):
    """The next ray of each path ``gb`` (batch rows; its surface point ``go``, a row of ``p``).

    A delta vertex reflects or refracts (``delta_scatter_helper``, u_lobe choosing by Fresnel) while
    the glossy / transmission limits allow; a non-delta vertex takes one BSDF sample, with Russian
    roulette after two non-delta bounces. The path's counters and flags are updated in place (``nb``
    counts every bounce: a delta vertex's ray goes on only while its next vertex is within the
    total limit, a non-delta vertex scatters only then, see ``continue_paths``); the new ray starts
    off the surface on the side it leaves to (``tracer.offset_origin``).
    """
    for j in range(go.shape[0]):
        i = go[j]
        g = gb[j]
        m = mat[i]
        px, py, pz = p[i, 0], p[i, 1], p[i, 2]
        eps = offset_distance(px, py, pz, ng_raw[i, 0], ng_raw[i, 1], ng_raw[i, 2])
        if delta[m]:
            ix, iy, iz, tr, tg, tb, refr = delta_scatter_helper(glass, mirror, ior, tint, m, ng_raw[i, 0],
                                                                ng_raw[i, 1], ng_raw[i, 2], ns_raw[i, 0],
                                                                ns_raw[i, 1], ns_raw[i, 2], d[g, 0], d[g, 1],
                                                                d[g, 2], u_lobe[j])
            if refr:
                ntr[g] += 1
            else:
                ngl[g] += 1
            prev_delta[g] = True
            seen_delta[g] = True
            nb[g] += 1
            survive[j] = ngl[g] <= max_glossy and ntr[g] <= max_transmission and nb[g] <= max_bounces
            if not survive[j]:
                continue
            gnx, gny, gnz = ng_raw[i, 0], ng_raw[i, 1], ng_raw[i, 2]
            if gnx * ix + gny * iy + gnz * iz < 0:
                eps = -eps
            new_o[j, 0], new_o[j, 1], new_o[j, 2] = px + gnx * eps, py + gny * eps, pz + gnz * eps
            new_d[j, 0], new_d[j, 1], new_d[j, 2] = ix, iy, iz
            new_beta[j, 0], new_beta[j, 1], new_beta[j, 2] = beta[g, 0] * tr, beta[g, 1] * tg, beta[g, 2] * tb
            continue
        ix, iy, iz, wr, wg, wb, valid = sample_kernel(kd, f0, spec_on, alpha, p_spec, m, ns[i, 0], ns[i, 1],
                                                      ns[i, 2], wo[i, 0], wo[i, 1], wo[i, 2], u_lobe[j], u1[j], u2[j])
        gnx, gny, gnz = ng[i, 0], ng[i, 1], ng[i, 2]
        valid = valid and gnx * ix + gny * iy + gnz * iz > 0
        br, bg, bb = beta[g, 0] * wr, beta[g, 1] * wg, beta[g, 2] * wb
        q = 1.0
        if nd[g] >= 2:
            q = min(max(max(max(br, bg), bb), 0.05), 1.0)
        nd[g] += 1
        nb[g] += 1
        prev_delta[g] = False
        chain[g] = False
        survive[j] = valid and u_rr[j] < q
        if not survive[j]:
            continue
        new_o[j, 0], new_o[j, 1], new_o[j, 2] = px + gnx * eps, py + gny * eps, pz + gnz * eps  # ng . wi > 0
        new_d[j, 0], new_d[j, 1], new_d[j, 2] = ix, iy, iz
        inv = np.float32(1.0 / q)
        new_beta[j, 0], new_beta[j, 1], new_beta[j, 2] = br * inv, bg * inv, bb * inv


def _tally(by_bounce, rows, nb, value, keep=None):
    """``continue_paths``' ``by_bounce``: the luminance of ``value`` (indirect light of the paths
    ``rows``, unique) in the column of their bounce counts ``nb`` (``keep``: which of them count)."""
    if by_bounce is None or len(rows) == 0:
        return
    lum = 0.2126 * value[:, 0] + 0.7152 * value[:, 1] + 0.0722 * value[:, 2]
    if keep is not None:
        lum = np.where(keep, lum, 0.0)
    by_bounce[rows, np.clip(nb, 1, by_bounce.shape[1]) - 1] += lum


def _accumulate(ind, caus, rows, value, chain):
    """Add per-path ``value`` to caustic or indirect radiance (``rows`` are unique: one per live path)."""
    if chain.all():
        caus[rows] += value
    elif not chain.any():
        ind[rows] += value
    else:
        caus[rows[chain]] += value[chain]
        ind[rows[~chain]] += value[~chain]
