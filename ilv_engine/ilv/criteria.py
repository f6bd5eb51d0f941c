"""Validity criteria and weights of 5D indirect light vectors (paper section 4.2).

A record computed at point B for direction sigma is valid at point A for
direction omega when

* spatial (4.2.1): |AB| < r_B (the record's radius: d_avg_B, see ``records``), the
  irradiance change predicted by the gradient, |AB| |grad E_B| / E_B, is below I_B,
  and cos(N_A, N_B) > S_curv (the curvature criterion); A also lies in front of
  B's tangent plane (Ward's test: a record is never used behind its surface);
* directional (4.2.2): cos(omega, sigma) > S_dir (only for view-dependent, glossy
  records; for diffuse surfaces the directional part collapses).

Weights:

    w_B     = (1 - |AB| / r_B) * 1 / (1 + |AB| |grad E_B| / E_B) * (cos(N_A, N_B) - S_curv) / (1 - S_curv)

(the paper writes d_avg_B where we write r_B: our radius is d_avg_B bounded by the
nearest surface the gather saw and by the pixel size, and the weight must reach 0
at the radius so that images stay continuous where records start or stop counting)
    w_sigma = (cos(omega, sigma) - S_dir) / (1 - S_dir)
    w       = w_B * w_sigma                                  (4.2.3, 0 <= w <= 1)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import jit


@dataclass
class Criteria:
    irradiance_change: float = 0.5   # I_B: largest relative irradiance change |AB| |grad E| / E allowed
    s_curv: float = 0.9              # S_curv: smallest cos(N_A, N_B)
    s_dir: float = 0.95              # S_dir: smallest cos(omega, sigma) for glossy records
    min_records: int = 2             # fewer valid records than this: compute a new record at A
    front_tolerance: float = 0.05    # how far behind B's tangent plane (in units of r_B) A may lie


def spatial_weight(crit: Criteria, a_pos, a_nrm, b_pos, b_nrm, b_radius, b_davg, b_grad_norm, b_e,
                   b_wall=None):
    """w_B of each (A, B) pair (arrays of equal length); 0 where a criterion fails.

    ``b_wall`` (optional, (k, 4)): the plane (n, n.P) of the nearest surface the record's
    gather hit, n facing B; A behind that plane is refused, so a record never serves
    points on the far side of a thin wall next to it.
    """
    return spatial_weight_rate(crit, a_pos, a_nrm, b_pos, b_nrm, b_radius, b_grad_norm / np.maximum(b_e, 1e-12),
                               b_wall)


def spatial_weight_rate(crit: Criteria, a_pos, a_nrm, b_pos, b_nrm, b_radius, b_rate, b_wall=None):
    """:func:`spatial_weight` with each record's |grad E| / E (``b_rate``) given."""
    ab = a_pos - b_pos
    dist = np.sqrt(np.einsum("ij,ij->i", ab, ab))
    cos_n = np.einsum("ij,ij->i", a_nrm, b_nrm)
    change = dist * b_rate
    behind = np.einsum("ij,ij->i", ab, 0.5 * (a_nrm + b_nrm)) < -crit.front_tolerance * b_radius
    valid = (dist < b_radius) & (cos_n > crit.s_curv) & (change < crit.irradiance_change) & ~behind
    if b_wall is not None:
        side = np.einsum("ij,ij->i", a_pos, b_wall[:, :3]) - b_wall[:, 3]
        valid &= side >= -1e-4 * np.maximum(b_radius, 1e-6)
    w = (1.0 - dist / np.maximum(b_radius, 1e-12)) / (1.0 + change) * (cos_n - crit.s_curv) / (1.0 - crit.s_curv)
    return np.where(valid & (w > 0), w, 0.0)


@jit.helper
def spatial_weight_kernel(ax, ay, az, anx, any_, anz, bx, by, bz, bnx, bny, bnz, radius, rate, w0, w1, w2, w3,
                          s_curv, irradiance_change, front_tolerance):
    """w_B of one (A, B) pair for compiled kernels (float32 scalars; B's wall plane w0..w3):
    :func:`spatial_weight_rate` written out."""
    abx, aby, abz = ax - bx, ay - by, az - bz
    dist = np.sqrt(abx * abx + aby * aby + abz * abz)
    cos_n = anx * bnx + any_ * bny + anz * bnz
    change = dist * rate
    half = np.float32(0.5)
    behind = (abx * (half * (anx + bnx)) + aby * (half * (any_ + bny)) + abz * (half * (anz + bnz))
              < -front_tolerance * radius)
    if not (dist < radius and cos_n > s_curv and change < irradiance_change) or behind:
        return np.float32(0.0)
    if ax * w0 + ay * w1 + az * w2 - w3 < np.float32(-1e-4) * max(radius, np.float32(1e-6)):
        return np.float32(0.0)
    one = np.float32(1.0)
    w = (one - dist / max(radius, np.float32(1e-12))) / (one + change) * (cos_n - s_curv) / (one - s_curv)
    return w if w > 0 else np.float32(0.0)


def directional_weight(crit: Criteria, omega, sigma):
    """w_sigma of each pair; 0 where cos(omega, sigma) <= S_dir."""
    c = np.einsum("ij,ij->i", omega, sigma)
    return np.where(c > crit.s_dir, (c - crit.s_dir) / (1.0 - crit.s_dir), 0.0)
