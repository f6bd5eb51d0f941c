"""Surface interactions: where a batch of rays met the scene, as arrays (section 3, the shading points of eq. 4).

A :class:`Surface` crosses every boundary between the integrator, the ILV cache and the viewport
session: the camera chain makes them, next-event estimation, the gather of equation (5) and the
cache's lookup read them. :func:`surface_at` builds one from closest hits in one compiled pass;
:func:`subset_of` and :func:`concat_surfaces` select and join them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import jit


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
    bary: np.ndarray = None  # (n, 2) barycentric (u, v) of the hit in its triangle (weights 1-u-v, u, v)
    bsdf: object = None      # per-point BSDF table (``MaterialTable``) where textures vary it; None: the scene's
    row: np.ndarray = None   # (n,) row of each point in ``bsdf`` (None with it)
    # (n,) world width of the camera ray's beam where it reached the point through mirrors or glass
    # (``integrator.differentials``); NaN where seen directly (the camera's pixel), None: not known
    footprint: np.ndarray = None
    # (n, 3) int32: the bounces (all, glossy, transmission) the camera path took to reach the point,
    # Cycles' counts; None: none (seen directly, or no camera path: a record's view-independent gather)
    chain: np.ndarray = None

    def lobes(self, materials):
        """``(table, rows)``: the BSDF rows of the points, in ``bsdf`` where textures made
        per-point rows, else the scene's ``materials`` at the points' material indices."""
        if self.bsdf is None:
            return materials, self.mat
        return self.bsdf, self.row


def surface_at(ctx, o, d, hits, sel=None):
    """:class:`Surface` of the rays ``sel`` (indices; all that hit when None) of the batch (o, d).

    ``ctx`` supplies the scene's corner normals and material ids and the triangles' geometric
    normals (``RenderContext``). The position is o + t d (as precise as the barycentric point at
    the offsets used); the shading normal is interpolated from the corners and kept on the
    geometric normal's side, and both face the incoming ray.
    """
    if sel is None:
        sel = np.nonzero(hits.hit)[0]
    k = len(sel)
    out = [np.empty((k, 3), np.float32) for _ in range(6)]
    prim = hits.prim[sel]
    _surface_kernel(o, d, hits.t, hits.u, hits.v, sel, prim, ctx.scene.normals, ctx.tri_ng, *out)
    p, ng, ns, ng_raw, ns_raw, wo = out
    bary = np.stack([hits.u[sel], hits.v[sel]], axis=1).astype(np.float32)
    s = Surface(p, ng, ns, ng_raw, ns_raw, ctx.scene.material_index[prim], wo, prim, bary)
    shading = getattr(ctx, "shading", None)
    return s if shading is None else shading.resolve(s)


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


def subset_of(s: Surface, i):
    """The interactions ``i`` of ``s`` (``s`` itself when ``i`` selects all of them in order)."""
    if len(i) == len(s.p) and (len(i) == 0 or (i[0] == 0 and i[-1] == len(i) - 1)):
        return s
    return Surface(*(None if a is None else a[i] for a in (s.p, s.ng, s.ns, s.ng_raw, s.ns_raw, s.mat, s.wo, s.prim,
                                                           s.bary)), bsdf=s.bsdf,
                   row=None if s.row is None else s.row[i],
                   footprint=None if s.footprint is None else s.footprint[i],
                   chain=None if s.chain is None else s.chain[i])


def repeat_surface(s: Surface, a, b, k):
    """The interactions a..b-1 of ``s``, each repeated ``k`` times in a row (a gather's rays)."""
    return Surface(*(None if x is None else np.repeat(x[a:b], k, axis=0)
                     for x in (s.p, s.ng, s.ns, s.ng_raw, s.ns_raw, s.mat, s.wo, s.prim, s.bary)), bsdf=s.bsdf,
                   row=None if s.row is None else np.repeat(s.row[a:b], k),
                   footprint=None if s.footprint is None else np.repeat(s.footprint[a:b], k),
                   chain=None if s.chain is None else np.repeat(s.chain[a:b], k, axis=0))


_ARRAYS = ("p", "ng", "ns", "ng_raw", "ns_raw", "mat", "wo", "prim", "bary")


def concat_surfaces(parts, materials=None):
    """One :class:`Surface` of the interactions of ``parts`` (a non-empty list), in order.

    Parts with per-point BSDF rows are joined into one table (``materials``, the scene's
    table, stands for the parts without: it is needed only when some part has rows)."""
    out = Surface(*(None if getattr(parts[0], f) is None else np.concatenate([getattr(q, f) for q in parts])
                    for f in _ARRAYS))
    if any(q.footprint is not None for q in parts):  # NaN (seen directly) where a part has none
        out.footprint = np.concatenate([np.full(len(q.p), np.nan, np.float32) if q.footprint is None
                                        else np.asarray(q.footprint, np.float32) for q in parts])
    if any(q.chain is not None for q in parts):  # no bounces where a part has none
        out.chain = np.concatenate([np.zeros((len(q.p), 3), np.int32) if q.chain is None
                                    else np.asarray(q.chain, np.int32) for q in parts])
    if all(q.bsdf is None for q in parts):
        return out
    if all(q.bsdf is parts[0].bsdf for q in parts):
        out.bsdf, out.row = parts[0].bsdf, np.concatenate([q.row for q in parts])
        return out
    if materials is None:
        raise ValueError("concat_surfaces: parts with per-point rows need the scene's material table")
    tables, rows, offset = [], [], 0
    for q in parts:
        tab, r = q.lobes(materials)
        tables.append(tab)
        rows.append(np.asarray(r, np.int64) + offset)
        offset += len(tab.kd)
    from .materials import concat_tables  # noqa: PLC0415

    out.bsdf, out.row = concat_tables(tables), np.concatenate(rows).astype(np.int32)
    return out


def empty_surface():
    """A :class:`Surface` of no interactions."""
    z3 = np.zeros((0, 3), np.float32)
    return Surface(z3, z3, z3, z3, z3, np.zeros(0, np.int32), z3, np.zeros(0, np.int32))
