"""Ray differentials through mirror and glass chains (Igehy 1999, "Tracing ray differentials").

A camera ray through the continuous pixel position (x, y) has two neighbours one pixel away, at
(x + 1, y) and (x, y + 1); its differentials are their offsets in origin and direction,
(dO/dx, dD/dx) and (dO/dy, dD/dy). Along the ray to a hit at distance t on a surface with normal
n they become position offsets (*transfer*)

    w  = dO + t dD,        dP = w + dt D,    dt = -(w . n) / (D . n)

and a mirror or glass event turns dD by the law of reflection or refraction differentiated, with
the change of the shading normal over the footprint, dn (from the triangle's corner normals):

    reflection  D' = D + 2 c n                     dD' = dD - 2 [(dD.n + D.dn) n + (D.n) dn]
    refraction  D' = D / eta + (c / eta - c_t) n   dD' = dD / eta + (dc / eta - dc_t) n + (c / eta - c_t) dn
                c = -D.n,  c_t = sqrt(1 - (1 - c^2) / eta^2),  dc = -(dD.n + D.dn),  dc_t = c dc / (eta^2 c_t)

(eta: the IOR ratio the ray crosses, as ``materials.delta_scatter`` uses it). The *footprint* of a
ray at a point, the world width of the beam of one pixel there, is sqrt(|(w_x x w_y) . D|): the
square root of the beam's cross-section at right angles to the ray, before its projection on the
surface, as ``ilv.records.pixel_footprint`` measures a pixel of the direct view. Through a glass
sphere it grows or shrinks with the sphere's lensing; the ILV records seen through glass take
their pixel bounds from it (paper section 4.2.1's screen-space radius bound), and a record is as
large as its surface allows, however the ray got there.

Only rays that meet a delta surface need these; the camera chain makes them at its first delta
event, so a scene without mirrors or glass computes none.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import generate_rays

_EPS_COS = 1e-4  # |D . n| below this is grazing: the transfer's dt is bounded there


@dataclass
class RayDifferentials:
    """Per ray (n, 3) float64: origin and direction offsets towards the neighbours in x and in y."""

    dox: np.ndarray
    doy: np.ndarray
    ddx: np.ndarray
    ddy: np.ndarray

    def subset(self, i):
        return RayDifferentials(self.dox[i], self.doy[i], self.ddx[i], self.ddy[i])


def camera_differentials(camera, fx, fy, o, d):
    """The differentials of the camera rays (o, d) through the continuous pixel positions (fx, fy):
    the rays one pixel right and one pixel down, minus these (pbrt's finite pixel offsets)."""
    ox, dx = generate_rays(camera, np.asarray(fx, np.float64) + 1.0, fy)
    oy, dy = generate_rays(camera, fx, np.asarray(fy, np.float64) + 1.0)
    o, d = np.asarray(o, np.float64), np.asarray(d, np.float64)
    return RayDifferentials(ox - o, oy - o, dx - d, dy - d)


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def beam(rd: RayDifferentials, t):
    """(w_x, w_y): the beam's offsets at distance ``t`` along the rays, before projection."""
    t = np.asarray(t, np.float64)[:, None]
    return rd.dox + t * rd.ddx, rd.doy + t * rd.ddy


def footprint(rd: RayDifferentials, d, t):
    """(n,) world width of one pixel's beam at distance ``t`` along the rays ``d``: the square root of
    its cross-section's area, |(w_x x w_y) . D| (w and the hit point's dP differ by multiples of D)."""
    wx, wy = beam(rd, t)
    return np.sqrt(np.abs(_dot(np.cross(wx, wy), np.asarray(d, np.float64))))


def transfer(rd: RayDifferentials, d, t, n):
    """(dP/dx, dP/dy): the hit point's offsets on the plane of normal ``n`` (either side) at ``t``."""
    d = np.asarray(d, np.float64)
    n = np.asarray(n, np.float64)
    dn = _dot(d, n)
    dn = np.where(np.abs(dn) < _EPS_COS, np.where(dn < 0, -_EPS_COS, _EPS_COS), dn)
    out = []
    for w in beam(rd, t):
        out.append(w - (_dot(w, n) / dn)[:, None] * d)
    return out[0], out[1]


def normal_differential(triangles, normals, prim, bary, dp):
    """d(shading normal) for the position offset ``dp`` (n, 3) on triangles ``prim`` at barycentric
    ``bary`` (u, v; weights 1 - u - v, u, v): the interpolated corner normal, normalised, differentiated
    (Igehy's dn/dx). In the stored orientation of the corner normals."""
    tri = np.asarray(triangles[prim], np.float64)
    nrm = np.asarray(normals[prim], np.float64)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    a, b, c = _dot(e1, e1), _dot(e1, e2), _dot(e2, e2)
    det = a * c - b * b
    det = np.where(np.abs(det) < 1e-30, 1e-30, det)
    r1, r2 = _dot(dp, e1), _dot(dp, e2)
    du, dv = (c * r1 - b * r2) / det, (a * r2 - b * r1) / det
    u, v = np.asarray(bary[:, 0], np.float64), np.asarray(bary[:, 1], np.float64)
    n_un = nrm[:, 0] * (1.0 - u - v)[:, None] + nrm[:, 1] * u[:, None] + nrm[:, 2] * v[:, None]
    length = np.maximum(np.linalg.norm(n_un, axis=1), 1e-30)
    n = n_un / length[:, None]
    dn_un = du[:, None] * (nrm[:, 1] - nrm[:, 0]) + dv[:, None] * (nrm[:, 2] - nrm[:, 0])
    return (dn_un - _dot(dn_un, n)[:, None] * n) / length[:, None]


def scatter(rd: RayDifferentials, d, t, new_d, refracted, eta, ns_raw, ng_raw, triangles, normals, prim, bary):
    """The differentials of the rays after a delta event at distance ``t``: ``d`` the incoming and
    ``new_d`` the outgoing directions (``materials.delta_scatter``'s), ``refracted`` which refracted
    and ``eta`` their IOR ratio (the material's IOR entering, its inverse leaving); ``ns_raw`` /
    ``ng_raw`` the stored normals at the hits (the normal is turned to face the incoming ray on the
    geometric normal's side, as ``delta_scatter`` does)."""
    d = np.asarray(d, np.float64)
    flip = np.where(_dot(np.asarray(ng_raw, np.float64), d) < 0, 1.0, -1.0)[:, None]
    n = np.asarray(ns_raw, np.float64) * flip
    dpx, dpy = transfer(rd, d, t, n)
    c = np.clip(-_dot(d, n), 0.0, 1.0)
    eta = np.where(refracted, np.asarray(eta, np.float64), 1.0)
    c_t = np.sqrt(np.maximum(1.0 - (1.0 - c * c) / (eta * eta), 1e-6))
    out = []
    for dp, dd in ((dpx, rd.ddx), (dpy, rd.ddy)):
        dn = normal_differential(triangles, normals, prim, bary, dp) * flip
        ddn = _dot(dd, n) + _dot(d, dn)
        reflect = dd - 2.0 * (ddn[:, None] * n + (-c)[:, None] * dn)
        dc = -ddn
        dc_t = c * dc / (eta * eta * c_t)
        refract = dd / eta[:, None] + (dc / eta - dc_t)[:, None] * n + (c / eta - c_t)[:, None] * dn
        out.append((dp, np.where(np.asarray(refracted)[:, None], refract, reflect)))
    (dpx, ddx), (dpy, ddy) = out
    return RayDifferentials(dpx, dpy, ddx, ddy)
