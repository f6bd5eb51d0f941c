"""Lookup and interpolation of the ILV cache (paper sections 4.2-4.4, equations 2-3).

A record computed at B for direction sigma is valid at A for direction omega when it passes the
criteria of section 4.2 (``criteria``); its weight is w = w_B w_sigma (4.2.3). The indirect
radiance at A seen from omega (light vectors, equations 2-3):

    Lind(A, omega) = kd_A / pi * E(A) + sum_i w_i M_i f_g,i(D_i -> sigma_i) cos(n_i, D_i) / sum_i w_i

with E(A) the normalized weighted interpolation of the records' irradiance extrapolated by their
gradients (``_irradiance_kernel``, one compiled pass: containment, w_B and the sums), and each
valid glossy record's light vector (D_i, M_i) giving the glossy radiance it saw from sigma_i (w_i
includes the directional weight w_sigma, so sigma_i is within S_dir of omega). Lcaust is
interpolated the same way as E (blurred caustics: the paper's caustic light vectors are future
work). W, the mean weight of the valid records (section 4.4), tells the render cache how well a
point is covered.

A record made through mirrors or glass may have a radius its beam's wide pixels set, past what
its surface allows (``records.validity_radius``): a point seen directly counts it only within its
``reach`` (the direct view's radius there), a point seen through mirrors or glass within all of
it (``query_floor``; the kernel takes ``min(radius, max(reach, floor))``).

Two mitigations of the irradiance cache's failures (``ILVSettings``, issue 16) act here: with
``clamp_extrapolation`` each record's extrapolated E is kept within [min, max] of the valid
records' own E per channel (no overshoot seams where gradients are steep); with ``leak_guard``
the kernel returns its valid pairs instead of sums, every pair of the lookup (diffuse and glossy)
gets one occlusion ray in one batch (``_leak_guard``), hidden pairs get w = 0, and the sums follow
(``_reduce_kernel``; both kernels sum through ``_add_pair``: with every flag off the irradiance
kernel adds each valid pair as it meets it, with the clamp it buffers a point's pairs first).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import jit
from .. import materials as bsdf
from ..sampling import luminance
from .criteria import directional_weight, spatial_weight_kernel, spatial_weight_rate
from ..tracer import offset_distances
from .spatial import cell_key

LOOKUP_FIELDS = ("count", "weight", "irradiance", "caustic", "glossy_count", "glossy")


@dataclass
class Lookup:
    """Interpolation results for a batch of shading points."""

    count: np.ndarray        # valid records (diffuse part)
    weight: np.ndarray       # W: mean weight of the valid records (section 4.4), 0 when none
    irradiance: np.ndarray   # (n, 3) interpolated E
    caustic: np.ndarray      # (n, 3) interpolated caustic irradiance
    glossy_count: np.ndarray
    glossy: np.ndarray       # (n, 3) interpolated glossy radiance (see the module docstring)

    @classmethod
    def empty(cls, n):
        return cls(np.zeros(n, np.int64), np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)),
                   np.zeros(n, np.int64), np.zeros((n, 3), np.float32))

    def update(self, rows, new):
        """Write lookup ``new`` of the points ``rows`` of this one into it."""
        for name in LOOKUP_FIELDS:
            getattr(self, name)[rows] = getattr(new, name)


def needs_irradiance(materials, mat):
    """Whether the materials ``mat`` have a diffuse lobe (a pure metal needs only the 5D lookup)."""
    return luminance(materials.kd[mat]) > 0


def _diffuse_at(materials, s):
    """Whether each shading point has a diffuse lobe (its own BSDF row: a texture may vary it)."""
    tab, rows = s.lobes(materials)
    return needs_irradiance(tab, rows)


def query_floor(s):
    """(n,) float32: the radius below which the points ``s`` ask no record to shrink: inf for a
    point seen through mirrors or glass (``s.footprint`` given and finite: a record's whole radius
    serves it), 0 for one seen directly (a record's ``reach`` holds). Bounding a point seen through
    glass by its own beam (4 of its pixels) instead made 2-3.5x the records on the sphere flakes
    (Sphere Flake 3, F12 256 x 256, 16 spp: 1,720 records against 698, 19.1 s against 14.5 s) for
    the same relMSE (0.1210 both; Sphere Flake 1 0.0141 against 0.0140)."""
    fp = getattr(s, "footprint", None)
    if fp is None:
        return np.zeros(len(s.p), np.float32)
    return np.where(np.isfinite(np.asarray(fp, np.float64)), np.inf, 0.0).astype(np.float32)


def budget_share(spatial, rec, settings, s, di, floor, max_bounces, pairs=None):
    """(len(di),) the share of the interpolated E that the points ``di`` of ``s`` keep under Cycles'
    total bounce limit: a point the camera reached through k mirror and glass events (``s.chain``)
    has ``max_bounces`` - k bounces left for its indirect light, and each valid record tells which
    share of its E came within j bounces (``records``' ``budget``); the shares are interpolated
    with the records' weights (1 where the chain took no bounce or leaves at least the profile's
    12: a record's paths keep within them). ``pairs``: the lookup's own valid (point of ``di``,
    record, w) pairs where it has them (the leak guard's), else they are found here."""
    out = np.ones(len(di), np.float32)
    if s.chain is None or len(di) == 0:
        return out
    left = max_bounces - np.asarray(s.chain[di, 0], np.int64)
    cut = left < rec.budget.shape[1]
    if not cut.any():
        return out
    if pairs is None:  # only the points that lose a share
        sel = np.nonzero(cut)[0]
        pq, pr, pw = _lookup_irradiance(spatial, rec, settings, s, di[sel], Lookup.empty(len(s.p)), floor, emit=True)
        pq = sel[pq]
    else:
        pq, pr, pw = pairs
        keep = cut[pq] & (pw > 0)
        pq, pr, pw = pq[keep], pr[keep], pw[keep]
    col = np.clip(left[pq], 0, rec.budget.shape[1]) - 1
    f = np.where(col >= 0, rec.budget[pr, np.maximum(col, 0)] / np.float32(255.0), 0.0)
    num = np.bincount(pq, weights=pw * f, minlength=len(di))
    den = np.bincount(pq, weights=pw, minlength=len(di))
    out[cut] = np.where(den[cut] > 0, num[cut] / np.maximum(den[cut], 1e-30), 1.0)
    return out


def lookup(store, materials, settings, s, tracer=None, max_bounces=None) -> Lookup:
    """Interpolate the records of ``store`` at shading points ``s`` (seen from s.wo); counts each
    record's uses. ``settings``: the cache's ``ILVSettings`` (criteria, use_gradient and the
    mitigations ``clamp_extrapolation`` and ``leak_guard``; the guard traces with ``tracer``).
    ``max_bounces`` (Cycles' total limit): points reached through mirrors or glass keep the share
    of E within what their camera chain left (``budget_share``)."""
    n = len(s.p)
    rec = store.records
    result = Lookup.empty(n)
    di = np.nonzero(_diffuse_at(materials, s))[0]
    guard = settings.leak_guard and tracer is not None
    # the irradiance lookup runs outside the lock, on a snapshot of the index (the shading
    # threads would otherwise take turns here). Records are appended, never moved: the ones the
    # snapshot names stay where they are while another thread inserts. Their radii may shrink
    # meanwhile (neighbour clamping; the snapshot's spheres stay supersets, the weight reads the
    # current radius) and a refresh may rewrite E, its gradient, Ec, M and D in place (each value
    # read is one of the record's estimates: the old or the refreshed one), see ``store``
    with store.lock:
        spatial = store.spatial.snapshot()
    floor = query_floor(s)
    diffuse = _lookup_irradiance(spatial, rec, settings, s, di, result, floor, emit=guard) if len(di) else None
    with store.lock:
        gi = np.nonzero(materials.spec_on[s.mat])[0]
        glossy = (_glossy_pairs(store, materials, settings.criteria, s, gi, floor)
                  if len(gi) and len(store.glossy) else None)
    pairs = None
    if guard:  # one occlusion test for every pair of the lookup, diffuse and glossy (outside the lock)
        sets = [] if diffuse is None else [(di[diffuse[0]], diffuse[1], diffuse[2])]
        _leak_guard(tracer, rec, s, sets + ([] if glossy is None else [glossy]))
        if diffuse is not None:
            pairs = diffuse
            diffuse = _reduce_irradiance(rec, settings, s, di, diffuse, result)
    if max_bounces is not None and s.chain is not None and len(di):
        result.irradiance[di] *= budget_share(spatial, rec, settings, s, di, floor, max_bounces, pairs)[:, None]
    with store.lock:
        if diffuse is not None:
            rec.uses[:len(diffuse)] += diffuse
        if glossy is not None:
            _reduce_glossy(materials, rec, s, gi, glossy, result)
    return result


def covered(materials, criteria, s, look):
    """Whether each point has at least ``min_records`` valid records (figure 2), in its diffuse
    part where it has one and in its glossy part where it has one."""
    need = criteria.min_records
    ok = (look.count >= need) | ~_diffuse_at(materials, s)
    glossy = materials.spec_on[s.mat]
    return ok & (~glossy | (look.glossy_count >= need))


def radiance(materials, s, look):
    """(Lind, Lcaust) at shading points from their lookups (equations 2-3, see the module docstring)."""
    tab, rows = s.lobes(materials)
    kd = tab.kd[rows]  # a texture modulates the cached irradiance here, at each point
    lind = kd / np.pi * look.irradiance + look.glossy
    lcaus = kd / np.pi * look.caustic
    return lind.astype(np.float32), lcaus.astype(np.float32)


def _lookup_irradiance(spatial, rec, settings, s, di, result, floor, emit=False):
    """The diffuse part of ``lookup`` at the points ``di``, in one compiled pass: E and Ec
    interpolated from the valid records, their count and W. Returns each record's uses; with
    ``emit``, the valid pairs (point of ``di``, record, w) instead, for ``_reduce_irradiance``."""
    crit = settings.criteria
    m = len(di)
    p = np.asarray(s.p[di], np.float64) - spatial.origin
    e_sum = np.zeros((m, 3))
    c_sum = np.zeros((m, 3))
    w_sum = np.zeros(m)
    count = np.zeros(m, np.int64)
    used = np.zeros(len(rec), np.int32)
    (k0, i0, s0), (k1, i1, s1) = spatial.tables
    a_pos = np.ascontiguousarray(s.p[di], np.float32)
    pq, pr, pw = _irradiance_kernel(
        p, a_pos, np.ascontiguousarray(s.ns[di], np.float32), float(spatial.h0),
        np.asarray(spatial.levels, np.int64), k0, i0, s0, k1, i1, s1, rec.position, rec.normal, rec.radius,
        rec.reach, np.ascontiguousarray(floor[di], np.float32), rec.change_rate, rec.wall, rec.irradiance, rec.gradient, rec.caustic, bool(settings.use_gradient),
        bool(settings.clamp_extrapolation), np.float32(crit.s_curv), np.float32(crit.irradiance_change),
        np.float32(crit.front_tolerance), bool(emit), e_sum, c_sum, w_sum, count, used)
    if emit:
        return pq, pr, pw
    _store_irradiance(result, di, e_sum, c_sum, w_sum, count)
    return used


def _store_irradiance(result, di, e_sum, c_sum, w_sum, count):
    safe = np.maximum(w_sum, 1e-30)[:, None]
    result.irradiance[di] = e_sum / safe
    result.caustic[di] = c_sum / safe
    result.count[di] = count
    result.weight[di] = np.where(count > 0, w_sum / np.maximum(count, 1), 0.0)


def _reduce_irradiance(rec, settings, s, di, pairs, result):
    """``_lookup_irradiance``'s sums from its emitted pairs (after the leak guard zeroed some).
    Returns each record's uses."""
    pq, pr, pw = pairs
    m = len(di)
    e_sum, c_sum, w_sum = np.zeros((m, 3)), np.zeros((m, 3)), np.zeros(m)
    count = np.zeros(m, np.int64)
    used = np.zeros(len(rec), np.int32)
    _reduce_kernel(pq, pr, pw, np.ascontiguousarray(s.p[di], np.float32), rec.position, rec.irradiance,
                   rec.gradient, rec.caustic, bool(settings.use_gradient), bool(settings.clamp_extrapolation),
                   e_sum, c_sum, w_sum, count, used)
    _store_irradiance(result, di, e_sum, c_sum, w_sum, count)
    return used


# Pairs of a query point and a record nearer than this many ray offsets need no leak-guard ray.
LEAK_GUARD_NEAR = 4.0


def _leak_guard(tracer, rec, s, pair_sets):
    """The leak guard (``ILVSettings.leak_guard``): one occlusion ray per valid (point, record)
    pair, from the point A offset along its normal to the record's position B offset along the
    record's normal (pairs nearer than ``LEAK_GUARD_NEAR`` offsets need none); occluded pairs get w = 0 in place (they stop counting: ``covered`` may then
    ask for records on A's side). ``pair_sets``: (rows of ``s``, records, w) arrays; every pair of
    them is traced in one batch."""
    if not pair_sets:  # no diffuse point and no glossy pair (e.g. a batch of metal points, no glossy record yet)
        return
    q = np.concatenate([rows for rows, _, _ in pair_sets])
    r = np.concatenate([recs for _, recs, _ in pair_sets])
    if len(q) == 0:
        return
    a_p, a_n = np.asarray(s.p, np.float32)[q], np.asarray(s.ns, np.float32)[q]
    b_p, b_n = rec.position[r], rec.normal[r]
    eps = np.maximum(offset_distances(a_p, a_n), offset_distances(b_p, b_n))
    # on a convex surface the chord from A to B dips below it: by |AB| angle(n_A, n_B) / 8 on a
    # sphere, by up to |AB| |n_A - n_B| / 4 over a crease (all the bend at one edge); both ends are
    # lifted by twice that along their normals, so a record is not hidden by its own surface
    # (the curvature criterion keeps the angle under 26 degrees). Convex: B below A's tangent plane
    # or A below B's. Elsewhere (a plane, a concave corner or crevice, where the chord runs above
    # the surface) the lift is the offset: a longer lift, not traced, could cross a surface near
    # the ends (the other side of a narrow crevice) and let the ray pass over what hides B.
    ab = b_p - a_p
    dist = np.linalg.norm(ab, axis=1)
    convex = (np.einsum("ij,ij->i", ab, a_n) < 0) | (np.einsum("ij,ij->i", ab, b_n) > 0)
    lift = (eps + np.where(convex, 0.5 * dist * np.linalg.norm(a_n - b_n, axis=1), 0.0))[:, None]
    a_o = a_p + a_n * lift
    d = (b_p + b_n * lift) - a_o
    far = dist > LEAK_GUARD_NEAR * eps
    fi = np.nonzero(far)[0]
    hidden = np.zeros(len(q), bool)
    if len(fi):
        hidden[fi] = tracer.occluded(a_o[fi], d[fi], np.full(len(fi), 1.0, np.float32))
    at = 0
    for _, _, w in pair_sets:
        w[hidden[at:at + len(w)]] = 0.0
        at += len(w)


def _glossy_pairs(store, materials, crit, s, gi, floor):
    """The valid (point, record, w) pairs of the glossy part of ``lookup`` at the points ``gi``
    (section 4.2.2: the leaf of omega only); points as rows of ``s``, ``floor`` their
    ``query_floor``."""
    rec = store.records
    q, r = store.glossy.contains(s.p[gi], s.wo[gi])
    sel = gi[q]
    same = rec.material[r] == s.mat[sel]
    sel, r = sel[same], r[same]
    radius = np.minimum(rec.radius[r], np.maximum(rec.reach[r], floor[sel]))
    w = spatial_weight_rate(crit, s.p[sel], s.ns[sel], rec.position[r], rec.normal[r], radius,
                            rec.change_rate[r], rec.wall[r])
    w = w * directional_weight(crit, s.wo[sel], rec.sigma[r])
    keep = w > 0
    return sel[keep], r[keep], w[keep]


def _reduce_glossy(materials, rec, s, gi, pairs, result):
    """The glossy part of ``lookup`` from its pairs (w = 0 pairs do not count)."""
    sel, r, w = pairs
    keep = w > 0
    sel, r, w = sel[keep], r[keep], w[keep]
    at = np.full(len(s.p), -1, np.int64)
    at[gi] = np.arange(len(gi))
    q = at[sel]
    m = len(gi)
    # each record's light vector (D_i, M_i) evaluated at its own normal and direction sigma_i
    # gives the glossy radiance it measured; the directional weight keeps sigma_i within S_dir
    # of omega. (Evaluating it at omega instead, as one virtual light, is exact only for a
    # point-like source: for light from extended surfaces it darkens highlights; the glossy
    # test scene showed -40 %.)
    f = bsdf.glossy_value(materials, rec.material[r], rec.normal[r], rec.sigma[r], rec.light_vector[r])
    lg = rec.glossy_magnitude[r] * f
    count = np.bincount(q, minlength=m)
    wsum = np.maximum(np.bincount(q, weights=w, minlength=m), 1e-30)[:, None]
    G = np.stack([np.bincount(q, weights=w * lg[:, c], minlength=m) for c in range(3)], 1)
    result.glossy_count[gi] = count
    result.glossy[gi] = G / wsum
    only = ~_diffuse_at(materials, s)[gi]  # W of pure glossy points: their glossy records' weight
    if only.any():
        g_only = gi[only]
        result.weight[g_only] = np.where(count[only] > 0, wsum[only, 0] / np.maximum(count[only], 1), 0.0)


@jit.helper
def _add_pair(i, r, w, ax, ay, az, b_pos, b_e, b_grad, b_caus, use_gradient, clamp, lo0, lo1, lo2, hi0, hi1,
              hi2, e_sum, c_sum, w_sum, count, used):
    """Point i's sums with one valid pair (record ``r``, weight w > 0): w, w E (extrapolated by the
    gradient, never below 0; with ``clamp`` within [lo, hi] per channel) and w Ec."""
    ddx, ddy, ddz = ax - b_pos[r, 0], ay - b_pos[r, 1], az - b_pos[r, 2]
    for c in range(3):
        ec = b_e[r, c]
        if use_gradient:
            ec = max(ec + (b_grad[r, c, 0] * ddx + b_grad[r, c, 1] * ddy + b_grad[r, c, 2] * ddz),
                     np.float32(0.0))
            if clamp:
                lo = lo0 if c == 0 else (lo1 if c == 1 else lo2)
                hi = hi0 if c == 0 else (hi1 if c == 1 else hi2)
                ec = min(max(ec, lo), hi)
        e_sum[i, c] += w * ec
        c_sum[i, c] += w * b_caus[r, c]
    w_sum[i] += w
    count[i] += 1
    used[r] += 1


@jit.helper
def _accumulate(i, pr, pw, a, b, ax, ay, az, b_pos, b_e, b_grad, b_caus, use_gradient, clamp,
                e_sum, c_sum, w_sum, count, used):
    """Point i's sums over its valid pairs a..b (records ``pr``, weights ``pw``; w <= 0 skipped),
    ``_add_pair`` by pair; with ``clamp`` each extrapolated E within [min, max] of the pairs' own E
    per channel."""
    lo0, lo1, lo2 = np.float32(np.inf), np.float32(np.inf), np.float32(np.inf)
    hi0, hi1, hi2 = np.float32(-np.inf), np.float32(-np.inf), np.float32(-np.inf)
    if clamp:
        for e in range(a, b):
            if pw[e] > 0:
                r = pr[e]
                lo0, hi0 = min(lo0, b_e[r, 0]), max(hi0, b_e[r, 0])
                lo1, hi1 = min(lo1, b_e[r, 1]), max(hi1, b_e[r, 1])
                lo2, hi2 = min(lo2, b_e[r, 2]), max(hi2, b_e[r, 2])
    for e in range(a, b):
        if pw[e] > 0:
            _add_pair(i, pr[e], pw[e], ax, ay, az, b_pos, b_e, b_grad, b_caus, use_gradient, clamp, lo0, lo1, lo2,
                      hi0, hi1, hi2, e_sum, c_sum, w_sum, count, used)


@jit.kernel
def _reduce_kernel(pq, pr, pw, a_pos, b_pos, b_e, b_grad, b_caus, use_gradient, clamp, e_sum, c_sum, w_sum,
                   count, used):
    """``_accumulate`` over pairs sorted by point (``pq``), one run of pairs per point."""
    a = 0
    n = pq.shape[0]
    while a < n:
        i = pq[a]
        b = a
        while b < n and pq[b] == i:
            b += 1
        _accumulate(i, pr, pw, a, b, a_pos[i, 0], a_pos[i, 1], a_pos[i, 2], b_pos, b_e, b_grad, b_caus,
                    use_gradient, clamp, e_sum, c_sum, w_sum, count, used)
        a = b


@jit.kernel
def _irradiance_kernel(p, a_pos, a_nrm, h0, levels, keys0, ids0, sph0, keys1, ids1, sph1, b_pos, b_nrm, b_radius,
                       b_reach, a_floor, b_rate, b_wall, b_e, b_grad, b_caus, use_gradient, clamp, s_curv, irradiance_change,
                       front_tolerance, emit, e_sum, c_sum, w_sum, count, used):
    """For each point (``p`` relative to the index's origin; ``a_pos``, ``a_nrm`` in world space):
    the records whose spheres contain it (each level's cell, in both tables) and their weights w_B;
    then the sums of w, w E and w Ec over the valid ones (``_add_pair``): each pair straight into
    them, or, with ``clamp``, the point's pairs buffered first (the range needs all of them,
    ``_accumulate``); or, with ``emit``, the valid pairs (point, record, w) returned for a later
    pass (the leak guard).
    Returns the pairs (empty without ``emit``). The records are met level by level, table by
    table, entry by entry. Neighbouring points mostly share cells: a table's range for a key is
    searched once per run."""
    keys_t = (keys0, keys1)
    ids_t = (ids0, ids1)
    sph_t = (sph0, sph1)
    slots = 2 * levels.shape[0]
    last = np.zeros(slots, np.uint64)
    have = np.zeros(slots, np.bool_)
    lo = np.zeros(slots, np.int64)
    hi = np.zeros(slots, np.int64)
    cap = 64 if not emit else max(64, 16 * p.shape[0])
    pq = np.empty(cap if emit else 0, np.int64)
    pr = np.empty(cap, np.int64)
    pw = np.empty(cap, np.float32)
    m = 0  # pairs kept (emit) / of the current point (clamp)
    direct = not emit and not clamp  # each valid pair goes straight into the sums, unbuffered
    inf = np.float32(np.inf)
    for i in range(p.shape[0]):
        x, y, z = np.float32(p[i, 0]), np.float32(p[i, 1]), np.float32(p[i, 2])
        ax, ay, az = a_pos[i, 0], a_pos[i, 1], a_pos[i, 2]
        anx, any_, anz = a_nrm[i, 0], a_nrm[i, 1], a_nrm[i, 2]
        start = m if emit else 0
        m = start
        for li in range(levels.shape[0]):
            key = cell_key(p[i, 0], p[i, 1], p[i, 2], 0, h0 * 2.0 ** levels[li], levels[li])
            for t in range(2):
                keys = keys_t[t]
                k = 2 * li + t
                if not have[k] or last[k] != key:
                    a = np.searchsorted(keys, key)
                    b = a
                    while b < keys.shape[0] and keys[b] == key:
                        b += 1
                    last[k], have[k], lo[k], hi[k] = key, True, a, b
                ids, sph = ids_t[t], sph_t[t]
                for e in range(lo[k], hi[k]):
                    dx, dy, dz = x - sph[e, 0], y - sph[e, 1], z - sph[e, 2]
                    if not dx * dx + dy * dy + dz * dz < sph[e, 3]:
                        continue
                    r = ids[e]
                    radius = min(b_radius[r], max(b_reach[r], a_floor[i]))
                    w = spatial_weight_kernel(ax, ay, az, anx, any_, anz, b_pos[r, 0], b_pos[r, 1], b_pos[r, 2],
                                              b_nrm[r, 0], b_nrm[r, 1], b_nrm[r, 2], radius, b_rate[r],
                                              b_wall[r, 0], b_wall[r, 1], b_wall[r, 2], b_wall[r, 3],
                                              s_curv, irradiance_change, front_tolerance)
                    if not w > 0:
                        continue
                    if direct:
                        _add_pair(i, r, w, ax, ay, az, b_pos, b_e, b_grad, b_caus, use_gradient, False, inf,
                                  inf, inf, inf, inf, inf, e_sum, c_sum, w_sum, count, used)
                        continue
                    if m == pr.shape[0]:
                        cap = 2 * pr.shape[0]
                        r2, w2 = np.empty(cap, np.int64), np.empty(cap, np.float32)
                        r2[:m], w2[:m] = pr[:m], pw[:m]
                        pr, pw = r2, w2
                        if emit:
                            q2 = np.empty(cap, np.int64)
                            q2[:m] = pq[:m]
                            pq = q2
                    if emit:
                        pq[m] = i
                    pr[m] = r
                    pw[m] = w
                    m += 1
        if clamp and not emit:
            _accumulate(i, pr, pw, 0, m, ax, ay, az, b_pos, b_e, b_grad, b_caus, use_gradient, clamp,
                        e_sum, c_sum, w_sum, count, used)
    if emit:
        return pq[:m].copy(), pr[:m].copy(), pw[:m].copy()
    return pq[:0].copy(), pr[:0].copy(), pw[:0].copy()
