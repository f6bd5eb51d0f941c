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
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import jit
from .. import materials as bsdf
from ..sampling import luminance
from .criteria import directional_weight, spatial_weight_kernel, spatial_weight_rate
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


def lookup(store, materials, settings, s) -> Lookup:
    """Interpolate the records of ``store`` at shading points ``s`` (seen from s.wo); counts each
    record's uses. ``settings``: the cache's ``ILVSettings`` (criteria, use_gradient)."""
    n = len(s.p)
    rec = store.records
    result = Lookup.empty(n)
    di = np.nonzero(_diffuse_at(materials, s))[0]
    # the irradiance lookup runs outside the lock, on a snapshot of the index (the shading
    # threads would otherwise take turns here); records are only appended, so the ones the
    # snapshot names stay as they are while another thread inserts
    with store.lock:
        spatial = store.spatial.snapshot()
    used = _lookup_irradiance(spatial, rec, settings, s, di, result) if len(di) else None
    with store.lock:
        if used is not None:
            rec.uses[:len(used)] += used
        glossy = materials.spec_on[s.mat]
        if glossy.any() and len(store.glossy):
            _lookup_glossy(store, materials, settings.criteria, s, np.nonzero(glossy)[0], result)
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


def _lookup_irradiance(spatial, rec, settings, s, di, result):
    """The diffuse part of ``lookup`` at the points ``di``, in one compiled pass: E and Ec
    interpolated from the valid records, their count and W. Returns each record's uses."""
    crit = settings.criteria
    m = len(di)
    p = np.asarray(s.p[di], np.float64) - spatial.origin
    e_sum = np.zeros((m, 3))
    c_sum = np.zeros((m, 3))
    w_sum = np.zeros(m)
    count = np.zeros(m, np.int64)
    used = np.zeros(len(rec), np.int32)
    (k0, i0, s0), (k1, i1, s1) = spatial.tables
    _irradiance_kernel(p, np.ascontiguousarray(s.p[di], np.float32), np.ascontiguousarray(s.ns[di], np.float32),
                       float(spatial.h0), np.asarray(spatial.levels, np.int64), k0, i0, s0, k1, i1, s1,
                       rec.position, rec.normal, rec.radius, rec.change_rate, rec.wall, rec.irradiance,
                       rec.gradient, rec.caustic, bool(settings.use_gradient), np.float32(crit.s_curv),
                       np.float32(crit.irradiance_change), np.float32(crit.front_tolerance),
                       e_sum, c_sum, w_sum, count, used)
    safe = np.maximum(w_sum, 1e-30)[:, None]
    result.irradiance[di] = e_sum / safe
    result.caustic[di] = c_sum / safe
    result.count[di] = count
    result.weight[di] = np.where(count > 0, w_sum / np.maximum(count, 1), 0.0)
    return used


def _lookup_glossy(store, materials, crit, s, gi, result):
    """The glossy part of ``lookup`` at the points ``gi`` (section 4.2.2: the leaf of omega only)."""
    rec = store.records
    q, r = store.glossy.contains(s.p[gi], s.wo[gi])
    sel = gi[q]
    same = rec.material[r] == s.mat[sel]
    q, r, sel = q[same], r[same], sel[same]
    w = spatial_weight_rate(crit, s.p[sel], s.ns[sel], rec.position[r], rec.normal[r], rec.radius[r],
                            rec.change_rate[r], rec.wall[r])
    w = w * directional_weight(crit, s.wo[sel], rec.sigma[r])
    keep = w > 0
    q, r, w = q[keep], r[keep], w[keep]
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


@jit.kernel
def _irradiance_kernel(p, a_pos, a_nrm, h0, levels, keys0, ids0, sph0, keys1, ids1, sph1, b_pos, b_nrm, b_radius,
                       b_rate, b_wall, b_e, b_grad, b_caus, use_gradient, s_curv, irradiance_change, front_tolerance,
                       e_sum, c_sum, w_sum, count, used):
    """For each point (``p`` relative to the index's origin; ``a_pos``, ``a_nrm`` in world space):
    the records whose spheres contain it (each level's cell, in both tables), their weights w_B,
    and the sums of w, w E (extrapolated by the gradient) and w Ec over the valid ones. The
    records are met level by level, table by table, entry by entry.
    Neighbouring points mostly share cells: a table's range for a key is searched once per run."""
    keys_t = (keys0, keys1)
    ids_t = (ids0, ids1)
    sph_t = (sph0, sph1)
    slots = 2 * levels.shape[0]
    last = np.zeros(slots, np.uint64)
    have = np.zeros(slots, np.bool_)
    lo = np.zeros(slots, np.int64)
    hi = np.zeros(slots, np.int64)
    for i in range(p.shape[0]):
        x, y, z = np.float32(p[i, 0]), np.float32(p[i, 1]), np.float32(p[i, 2])
        ax, ay, az = a_pos[i, 0], a_pos[i, 1], a_pos[i, 2]
        anx, any_, anz = a_nrm[i, 0], a_nrm[i, 1], a_nrm[i, 2]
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
                    w = spatial_weight_kernel(ax, ay, az, anx, any_, anz, b_pos[r, 0], b_pos[r, 1], b_pos[r, 2],
                                              b_nrm[r, 0], b_nrm[r, 1], b_nrm[r, 2], b_radius[r], b_rate[r],
                                              b_wall[r, 0], b_wall[r, 1], b_wall[r, 2], b_wall[r, 3],
                                              s_curv, irradiance_change, front_tolerance)
                    if not w > 0:
                        continue
                    ddx, ddy, ddz = ax - b_pos[r, 0], ay - b_pos[r, 1], az - b_pos[r, 2]
                    for c in range(3):
                        ec = b_e[r, c]
                        if use_gradient:
                            ec = max(ec + (b_grad[r, c, 0] * ddx + b_grad[r, c, 1] * ddy + b_grad[r, c, 2] * ddz),
                                     np.float32(0.0))
                        e_sum[i, c] += w * ec
                        c_sum[i, c] += w * b_caus[r, c]
                    w_sum[i] += w
                    count[i] += 1
                    used[r] += 1
