"""Indirect light vector records (paper sections 2.1 and 3): the arrays, and their computation.

``compute`` turns the hemisphere gather of equation (5) at shading points into the records'
fields: irradiance E, its translational gradient (equation 6), the light vector D of equation (2),
the glossy magnitude M of equation (3), d_avg, the plane of the nearest wall and the validity
radius (section 4.2.1). ``Records`` stores them, one array per field.

One record, computed at point B for the direction sigma it was seen from, holds

====================  =========  ====================================================
field                 shape      meaning
====================  =========  ====================================================
position              (3,) f32   x_B
normal                (3,) f32   n_B (shading normal, facing the viewer)
sigma                 (3,) f32   the incoming view direction (towards the viewer)
light_vector          (3,) f32   D of equation (2), unit length (luminance-weighted; for glossy
                                 records weighted by the glossy lobe too, see ``compute``)
irradiance            (3,) f32   E_B = integral of L_i cos (RGB), indirect light only
gradient              (3,3) f32  dE/dx: rows RGB, columns world x, y, z (Ward & Heckbert's
                                 translational gradient, the paper's equation (6) made exact
                                 for the cosine-weighted cells)
caustic               (3,) f32   irradiance reached through mirrors/glass only (Lcaust)
glossy_magnitude      (3,) f32   M of equation (3) for the glossy lobe (0 for diffuse records)
wall                  (4,) f32   plane (n, n.P) of the nearest surface the gather hit, n facing B:
                                 a record is never used behind that plane (thin walls)
d_avg                 f32        harmonic mean distance to the surfaces the gather saw
radius                f32        validity radius: min(d_avg, nearest gather hit, curvature limit)
reach                 f32        the radius a point seen directly may use (below ``radius`` only
                                 for records made through mirrors or glass, whose radius a wide
                                 beam set: see ``validity_radius``)
curvature             f32        |dn/dx| of the surface at B (from the triangle's corner normals)
material              i32        material index (glossy records serve only their material)
created               i32        frame (or render) number of creation (or of the last refresh, ``refresh``)
uses                  i32        how many lookups used the record
gathers               i32        hemisphere gathers averaged into the record (1; more after ``refresh``)
change_rate           f32        |grad E| / E in luminance (the irradiance-change criterion's rate,
                                 derived once at insertion: lookups then need neither field)
budget                (12,) u8   F_j x 255: the share of E (luminance) its gather's paths brought
                                 back within j bounces, j = 1..12 (a point the camera reached
                                 through k mirror and glass events keeps Cycles' total limit
                                 minus k: ``lookup.budget_share``)
====================  =========  ====================================================

That is 184 bytes a record (``BYTES_PER_RECORD``).
"""
from __future__ import annotations

import numpy as np

from .. import materials as bsdf
from ..integrator import continue_paths
from ..sampling import cosine_hemisphere, dot, luminance, orthonormal_basis
from ..tracer import offset_origin

NEAREST_HIT_MARGIN = 0.85  # a wall seen at a slant is nearer than the nearest gather hit on it
BUDGET_BOUNCES = 12  # the bounce counts a record's ``budget`` tells apart (Cycles' default total limit)

FIELDS = {
    "position": ((3,), np.float32),
    "normal": ((3,), np.float32),
    "sigma": ((3,), np.float32),
    "light_vector": ((3,), np.float32),
    "irradiance": ((3,), np.float32),
    "gradient": ((3, 3), np.float32),
    "caustic": ((3,), np.float32),
    "glossy_magnitude": ((3,), np.float32),
    "wall": ((4,), np.float32),
    "d_avg": ((), np.float32),
    "radius": ((), np.float32),
    "reach": ((), np.float32),
    "curvature": ((), np.float32),
    "material": ((), np.int32),
    "created": ((), np.int32),
    "uses": ((), np.int32),
    "gathers": ((), np.int32),
    "change_rate": ((), np.float32),
    "budget": ((BUDGET_BOUNCES,), np.uint8),
}
BYTES_PER_RECORD = sum(int(np.prod(shape, dtype=np.int64)) * np.dtype(dt).itemsize for shape, dt in FIELDS.values())


class Records:
    """A growable struct of arrays; ``records.position[:len(records)]`` etc."""

    def __init__(self, capacity=1024):
        self._n = 0
        self._cap = 0
        for name, (shape, dt) in FIELDS.items():
            setattr(self, "_" + name, np.zeros((0,) + shape, dt))
        self._grow(capacity)

    def __len__(self):
        return self._n

    def _grow(self, need):
        cap = max(need, 2 * self._cap, 1024)
        for name, (shape, dt) in FIELDS.items():
            old = getattr(self, "_" + name)
            new = np.zeros((cap,) + shape, dt)
            new[:self._n] = old[:self._n]
            setattr(self, "_" + name, new)
        self._cap = cap

    def __getattr__(self, name):
        if name in FIELDS:
            return getattr(self, "_" + name)[:self._n]
        raise AttributeError(name)

    def append(self, **fields):
        """Append k records given as arrays (missing fields are zero); returns their ids."""
        k = len(next(iter(fields.values())))
        if self._n + k > self._cap:
            self._grow(self._n + k)
        for name, value in fields.items():
            getattr(self, "_" + name)[self._n:self._n + k] = value
        ids = np.arange(self._n, self._n + k)
        self._n += k
        return ids

    def clear(self):
        for name in FIELDS:
            getattr(self, "_" + name)[:self._n] = 0
        self._n = 0

    @property
    def nbytes(self):
        return self._n * BYTES_PER_RECORD


# -- record computation: the hemisphere gather of equation (5) -----------------------------------
def compute(ctx, rt, settings, s, rng, cancel=None, footprint=None, diagonal=1.0, frame=0, direct=None):
    """The fields of records at shading points ``s`` (seen from s.wo), all but ``change_rate``
    (``with_change_rate`` derives it; the store's ``insert`` does).

    ``settings`` are the cache's ``ILVSettings`` (gather size, radius bounds, criteria),
    ``footprint`` the world-space size of one pixel at each point (None: no pixel bound, see
    ``pixel_footprint``), ``direct`` the direct view's (``pixel_footprint`` without the beams; None:
    ``footprint``; it sets ``reach``), ``diagonal`` the scene's bounding-box diagonal (the radii's
    other unit).
    The gather runs in batches of at most ``rt.max_rays_per_batch`` rays.
    """
    M, N = settings.gather_m, settings.gather_n
    C = M * N
    n = len(s.p)
    out = {k: [] for k in ("irradiance", "caustic", "light_vector", "gradient", "d_avg", "d_min",
                           "glossy_magnitude", "wall", "budget")}
    step = max(1, rt.max_rays_per_batch // C)
    for a in range(0, n, step):
        _gather_batch(ctx, rt, s, a, min(n, a + step), M, N, rng, cancel, out)
    d_avg = np.concatenate(out["d_avg"])
    kappa = curvature(ctx, s.prim)
    through = None if getattr(s, "footprint", None) is None else ~np.isnan(np.asarray(s.footprint, np.float64))
    d_min = np.concatenate(out["d_min"])
    footprint = np.full(n, np.inf) if footprint is None else footprint
    radius, d_avg_r = validity_radius(settings, d_avg, d_min, kappa, footprint, diagonal, through)
    reach = radius
    if through is not None and through.any():  # the direct view's rule at the points seen through glass
        direct_r, _ = validity_radius(settings, d_avg, d_min, kappa, footprint if direct is None else direct, diagonal)
        reach = np.where(through, np.minimum(direct_r, radius), radius)
    d_avg = d_avg_r
    fields = {
        "position": s.p, "normal": s.ns, "sigma": s.wo,
        "light_vector": np.concatenate(out["light_vector"]),
        "irradiance": np.concatenate(out["irradiance"]),
        "gradient": np.concatenate(out["gradient"]),
        "caustic": np.concatenate(out["caustic"]),
        "glossy_magnitude": np.concatenate(out["glossy_magnitude"]),
        "wall": np.concatenate(out["wall"]),
        "d_avg": d_avg, "radius": radius, "reach": reach, "curvature": kappa, "material": s.mat,
        "created": np.full(n, frame, np.int32), "uses": np.zeros(n, np.int32),
        "gathers": np.ones(n, np.int32),
        "budget": np.concatenate(out["budget"]),
    }
    return fields


def validity_radius(settings, d_avg, d_min, kappa, footprint, diagonal, through=None):
    """(radius, d_avg) of records (section 4.2.1): ``radius_scale`` d_avg, within the curvature
    limit arccos(S_curv) / |dn/dx|, between the bounds in units of the diagonal and of pixels
    (``footprint``: one pixel's world size, inf without a camera), never across the nearest
    surface the gather saw (``d_min``, thin walls). d_avg comes back at least the radius.

    ``through`` (optional, (n,) bool): the points seen through mirrors or glass (their footprint the
    beam's). Their pixels' lower bound never makes a record larger than its surface allows (d_avg,
    curvature): a diverging lens's wide beam forced records of a quarter of the diagonal there.
    The bound still wins over the nearest hit there (a beam of pixels wider than the gap to a wall
    needs no finer record), so such a record serves points seen directly only within its
    ``reach``, the radius the direct view's rule gives (``compute``; ``lookup.query_floor``; points
    seen through glass use all of it): wall records 1.1 above Sphere Flake 3's floor, radius 2.3
    where the floor allows 0.95, made its walls 6 % too bright near the floor."""
    st = settings
    with np.errstate(divide="ignore"):
        curv_limit = np.where(kappa > 0, np.arccos(st.criteria.s_curv) / kappa, np.inf)
    radius = np.minimum(st.radius_scale * d_avg, curv_limit)
    px = footprint
    # no pixel bound without a camera (inf): 0 there, so min_radius_pixels = 0 (the spacing off) needs no 0 * inf
    lo = st.min_radius * diagonal + st.min_radius_pixels * np.where(np.isfinite(px), px, 0.0)
    hi = np.minimum(st.max_radius * diagonal, np.where(np.isfinite(px), st.max_radius_pixels * px, np.inf))
    # a very large pixel (seen through a diverging lens) or a tiny one: the diagonal's bounds win
    lo = np.minimum(lo, st.max_radius * diagonal)
    if through is not None:
        lo = np.where(through, np.minimum(lo, np.maximum(radius, st.min_radius * diagonal)), lo)
    hi = np.maximum(hi, lo)
    radius = np.clip(radius, lo, hi)
    # Never reach across the nearest surface the gather saw (thin walls): the radius stays
    # within that distance (with a margin: a wall seen at a slant is nearer than its hit),
    # except where the minimum radius wins; there the lookup's half-space test against the
    # plane of the nearest surface (criteria.spatial_weight) keeps records on their side.
    radius = np.minimum(radius, np.maximum(NEAREST_HIT_MARGIN * d_min, lo))
    d_avg = np.clip(np.where(np.isfinite(d_avg), d_avg, radius), radius, None)
    return radius, d_avg


def pixel_footprint(camera, p, through=None):
    """World-space size of one pixel of ``camera`` at points p: inf without a camera and for points
    not in front of it (a point behind the camera, seen in a mirror, has no pixel size there).
    ``through`` (optional, (n,)): the footprints the camera chain carried to points it reached
    through mirrors or glass (``Surface.footprint``; NaN where seen directly), which replace the
    direct view's where they are given."""
    if camera is None:
        out = np.full(len(p), np.inf)
    else:
        per_unit = 2.0 / (abs(camera.projection_matrix[1, 1]) * camera.height)
        if camera.is_ortho:
            out = np.full(len(p), per_unit)
        else:
            depth = -(np.c_[p, np.ones(len(p))] @ camera.view_matrix.T)[:, 2]
            out = np.where(depth > 0, np.maximum(depth, 1e-6) * per_unit, np.inf)
    if through is not None:
        through = np.asarray(through, np.float64)
        out = np.where(np.isnan(through), out, through)
    return out


def with_change_rate(fields):
    """``fields`` with ``change_rate`` = |grad E| / E in luminance (the irradiance-change
    criterion's rate, section 4.2.1), derived from ``gradient`` and ``irradiance`` when both are given."""
    if "gradient" not in fields or "irradiance" not in fields:
        return fields
    grad = norm(luminance_gradient(np.asarray(fields["gradient"], np.float32)))
    return dict(fields, change_rate=grad / np.maximum(luminance(np.asarray(fields["irradiance"])), 1e-12))


def finite_rows(fields):
    """(k,) bool: the records of ``fields`` (arrays by ``FIELDS`` name) whose every field is finite.
    A record with a NaN or an infinity covers nothing (its weights are NaN), so it is not stored."""
    ok = None
    for value in fields.values():
        v = np.asarray(value)
        if v.dtype.kind != "f":
            continue
        row = np.isfinite(v.reshape(len(v), -1)).all(axis=1)
        ok = row if ok is None else ok & row
    return ok


def norm(v, axis=1, keepdims=False):
    """|v| along ``axis`` in float32, computed again in float64 where the squares overflow float32
    (a very bright light: |v| ~ 1e20 is finite, its square is not)."""
    with np.errstate(over="ignore"):
        n = np.linalg.norm(v, axis=axis, keepdims=keepdims)
    bad = ~np.isfinite(n)
    if bad.any():
        n = n.astype(np.float64)
        n[bad] = np.linalg.norm(np.asarray(v, np.float64), axis=axis, keepdims=keepdims)[bad]
        n = n.astype(np.float32) if np.asarray(v).dtype == np.float32 else n
    return n


def luminance_gradient(grad):
    """(k, 3, 3) RGB x xyz gradients -> (k, 3) luminance gradients."""
    return np.einsum("c,kcx->kx", np.array([0.2126, 0.7152, 0.0722], grad.dtype), grad)


def curvature(ctx, prim):
    """|dn/dx| of the triangles' corner normals: largest normal change per unit length over the edges."""
    if prim is None or len(prim) == 0:
        return np.zeros(0 if prim is None else len(prim), np.float32)
    v = ctx.scene.triangles[prim]
    n = ctx.scene.normals[prim]
    best = np.zeros(len(prim), np.float32)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        dn = np.linalg.norm(n[:, a] - n[:, b], axis=1)
        dx = np.linalg.norm(v[:, a] - v[:, b], axis=1)
        best = np.maximum(best, dn / np.maximum(dx, 1e-12))
    return best


def translational_gradient(L, R, M, N, t, b):
    """Ward & Heckbert's translational irradiance gradient for cosine-weighted M x N cells.

    L: (n, M, N, 3) cell radiance, R: (n, M, N) hit distances (inf: nothing hit),
    t, b: (n, 3) the tangent frame of the cells' azimuth. Returns (n, 3 colours, 3 axes).
    This is the paper's equation (6) with the cells' boundaries moving exactly
    (Ward & Heckbert 1992; Krivanek et al., irradiance caching course notes).
    """
    j = np.arange(M)
    sin_m = np.sqrt(j / M)              # sin(theta_j-): u1 = sin^2(theta)
    sin_p = np.sqrt((j + 1) / M)        # sin(theta_j+)
    cos2_m = 1.0 - j / M
    k = np.arange(N)
    phi = 2 * np.pi * (k + 0.5) / N
    phi_m = 2 * np.pi * k / N
    # 0 for inf; a hit nearer than a ray's offset (a point in the very corner of two walls, whose
    # grazing cells meet the other wall at t = 0) counts as at the offset: 1 / 0 made the record's
    # gradient NaN, and ``ILVCache.insert`` dropped it (its gather wasted, the point left to RT)
    inv_r = 1.0 / np.maximum(R, 1e-4)
    # zenith boundaries between rings j-1 and j (j >= 1), per azimuth k
    r1 = np.maximum(inv_r[:, 1:], inv_r[:, :-1])  # 1 / min(R)
    c1 = (sin_m[1:] * cos2_m[1:])[None, :, None, None] * r1[..., None] * (L[:, 1:] - L[:, :-1])
    s1 = c1.sum(axis=1) * (2 * np.pi / N)  # (n, N, 3)
    # azimuth boundaries between k-1 and k
    r2 = np.maximum(inv_r, np.roll(inv_r, 1, axis=2))
    c2 = (sin_p - sin_m)[None, :, None, None] * r2[..., None] * (L - np.roll(L, 1, axis=2))
    s2 = c2.sum(axis=1)  # (n, N, 3)
    u = np.cos(phi)[None, :, None] * t[:, None, :] + np.sin(phi)[None, :, None] * b[:, None, :]
    v = -np.sin(phi_m)[None, :, None] * t[:, None, :] + np.cos(phi_m)[None, :, None] * b[:, None, :]
    return np.einsum("nkc,nkx->ncx", s1, u) + np.einsum("nkc,nkx->ncx", s2, v)


def _stratified_cells(k, M, N, rng):
    """(u1, u2) of k points' M x N stratified cells, one jittered sample each, flattened."""
    C = M * N
    j = np.repeat(np.arange(M), N)[None, :]
    kk = np.tile(np.arange(N), M)[None, :]
    return ((j + rng.random((k, C))) / M).ravel(), ((kk + rng.random((k, C))) / N).ravel()


def _gather_batch(ctx, rt, s, a, b, M, N, rng, cancel, out):
    """Equation (5) at points a..b of ``s``: cosine-weighted M x N cells, one path each; appends
    each record's E, Ec, D, gradient, d_avg, nearest hit, M and wall plane to the lists in ``out``."""
    C, k = M * N, b - a
    ns, ng, p, mat = s.ns[a:b], s.ng[a:b], s.p[a:b], s.mat[a:b]
    t, bt = orthonormal_basis(ns)
    u1, u2 = _stratified_cells(k, M, N, rng)
    local = cosine_hemisphere(u1, u2).astype(np.float32)
    rep = np.repeat(np.arange(k), C)
    wi = (local[:, :1] * t[rep] + local[:, 1:2] * bt[rep] + local[:, 2:3] * ns[rep]).astype(np.float32)
    valid = dot(ng[rep], wi) > 0
    vi = np.nonzero(valid)[0]
    L = np.zeros((k * C, 3), np.float32)
    Lc = np.zeros((k * C, 3), np.float32)
    R = np.full(k * C, np.inf, np.float32)
    first = np.empty(len(vi), np.float32)
    first_prim = np.empty(len(vi), np.int32)
    by_bounce = np.zeros((len(vi), BUDGET_BOUNCES), np.float32)
    li, lc = continue_paths(ctx, rt, offset_origin(p[rep[vi]], ng[rep[vi]], wi[vi]), wi[vi], rng, cancel,
                            first_hit=first, first_prim=first_prim, by_bounce=by_bounce)
    share = np.zeros((k * C, BUDGET_BOUNCES), np.float32)
    share[vi] = by_bounce
    share = np.cumsum(share.reshape(k, C, BUDGET_BOUNCES).sum(axis=1, dtype=np.float64), axis=1)
    total = share[:, -1:]
    share = np.where(total > 0, share / np.maximum(total, 1e-30), 1.0)
    L[vi], Lc[vi], R[vi] = li, lc, first
    P = np.full(k * C, -1, np.int32)
    P[vi] = first_prim
    L4 = L.reshape(k, M, N, 3)
    E = np.pi * L4.mean(axis=(1, 2))
    Ec = np.pi * Lc.reshape(k, C, 3).mean(axis=1)
    # light vector D (eq. 2): integral of L_i w_i dw, estimated with the cells' pdf cos/pi
    cos = np.maximum(local[:, 2], 1e-3)
    dvec = (luminance(L) * np.pi / cos)[:, None] * wi
    D = dvec.reshape(k, C, 3).mean(axis=1)
    Dn = norm(D, keepdims=True)
    D = np.where(Dn > 1e-12, D / np.maximum(Dn, 1e-30), ns)
    Rk = R.reshape(k, C)
    hit = np.isfinite(Rk)
    with np.errstate(divide="ignore"):
        inv = np.where(hit, 1.0 / np.maximum(Rk, 1e-12), 0.0)
    cnt = hit.sum(axis=1)
    d_avg = np.where(cnt > 0, cnt / np.maximum(inv.sum(axis=1), 1e-30), np.inf)
    d_min = np.where(cnt > 0, np.where(hit, Rk, np.inf).min(axis=1), np.inf)
    # the plane of the nearest surface seen, its normal turned towards B
    near_cell = np.argmin(np.where(hit, Rk, np.inf), axis=1)
    flat = np.arange(k) * C + near_cell
    prim = P[flat]
    n_w = np.where((prim >= 0)[:, None], ctx.tri_ng[np.maximum(prim, 0)], 0.0)
    hit_pt = p + wi[flat] * np.where(cnt > 0, d_min, 0.0)[:, None]
    n_w = n_w * np.where(dot(n_w, p - hit_pt) < 0, -1.0, 1.0)[:, None]
    wall = np.concatenate([n_w, dot(n_w, hit_pt)[:, None]], axis=1)
    G = translational_gradient(L4.astype(np.float64), Rk.reshape(k, M, N).astype(np.float64), M, N, t, bt)
    Mg = np.zeros((k, 3), np.float32)
    glossy = ctx.materials.spec_on[mat]
    if glossy.any():
        Mg[glossy], D[glossy] = glossy_magnitude(ctx, rt, s, a + np.nonzero(glossy)[0], M, N, rng, cancel)
    out["irradiance"].append(E)
    out["caustic"].append(Ec)
    out["light_vector"].append(D)
    out["gradient"].append(G.astype(np.float32))
    out["d_avg"].append(d_avg)
    out["d_min"].append(d_min)
    out["glossy_magnitude"].append(Mg)
    out["wall"].append(wall.astype(np.float32))
    out["budget"].append(np.round(255.0 * np.clip(share, 0.0, 1.0)).astype(np.uint8))


def glossy_magnitude(ctx, rt, s, g, M, N, rng, cancel):
    """The glossy lobe's light vector at points ``g`` of ``s``: (M, D) with D = the lobe-weighted
    mean incoming direction (equation 2 with the BRDF of the lobe inside the integral) and M from
    equation (3), M = L_g(B, sigma) / (f_g(D -> sigma) cos(n, D)).

    Weighting D by the lobe keeps it inside the lobe, where f_g(D -> sigma) is large: with
    the plain equation (2) direction a glossy M is the quotient of two small numbers.
    """
    C = M * N
    rep = np.repeat(g, C)
    u1, u2 = _stratified_cells(len(g), M, N, rng)
    wi, w, valid = bsdf.sample_glossy(ctx.materials, s.mat[rep], s.ns[rep], s.wo[rep], u1, u2)
    valid &= dot(s.ng[rep], wi) > 0
    vi = np.nonzero(valid)[0]
    li, lc = continue_paths(ctx, rt, offset_origin(s.p[rep[vi]], s.ng[rep[vi]], wi[vi]), wi[vi], rng, cancel)
    val = np.zeros((len(rep), 3), np.float32)
    val[vi] = w[vi] * (li + lc)
    Lg = val.reshape(len(g), C, 3).mean(axis=1)
    D = (luminance(val)[:, None] * wi).reshape(len(g), C, 3).sum(axis=1)
    Dn = norm(D, keepdims=True)
    reflect = 2.0 * dot(s.wo[g], s.ns[g])[:, None] * s.ns[g] - s.wo[g]
    D = np.where(Dn > 1e-12, D / np.maximum(Dn, 1e-30), reflect).astype(np.float32)
    fD = bsdf.glossy_value(ctx.materials, s.mat[g], s.ns[g], s.wo[g], D)
    Mg = np.where(luminance(fD)[:, None] > 1e-8, Lg / np.maximum(fD, 1e-8), 0.0)
    return Mg, D
