"""The 5D indirect light vector cache (paper sections 2.1.2, 3 and 4.2-4.4).

Records (``records.Records``) live in a 5D structure: positions x directions.

* Spatial part: every record's validity sphere is in one ``SpatialIndex``.
* Directional part: records on view-dependent (glossy) surfaces are also filed
  under the leaf face of the recursive ``Icosahedron`` that holds their sigma, one
  spatial index per leaf face; a lookup for direction omega searches the face of
  omega only (section 4.2.2). For diffuse surfaces the directional part
  collapses: their indirect light does not depend on the view direction, so every
  record serves every direction.

The indirect radiance at A seen from omega (light vectors, equations 2-3):

    Lind(A, omega) = kd_A / pi * E(A) + sum_i w_i M_i f_g,i(D_i -> sigma_i) cos(n_i, D_i) / sum_i w_i

with E(A) the normalized weighted interpolation of the records' irradiance
extrapolated by their gradients, and each valid glossy record's light vector
(D_i, M_i) giving the glossy radiance it saw from sigma_i (w_i includes the
directional weight w_sigma, so sigma_i is within S_dir of omega). Lcaust is interpolated the
same way as E (blurred caustics: the paper's caustic light vectors are future work).

Lookup protocol (figure 2, batched): query all shading points; the ones with
fewer than ``min_records`` valid records get new records computed by the
hemisphere gather of equation (5), in rounds: each round turns a random subset
of the uncovered points into records (so scan-line order leaves no bias, section
2.1.2), inserts them and queries the rest again.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from .. import jit
from .. import materials as bsdf
from ..integrator import Cancelled, Surface, concat_surfaces, continue_paths, gather_cells, indirect_gather, subset_of
from ..sampling import cosine_hemisphere, dot, luminance, orthonormal_basis
from ..tracer import offset_origin
from .criteria import Criteria, directional_weight, spatial_weight_kernel, spatial_weight_rate
from .spatial import cell_key
from .icosahedron import Icosahedron
from .records import Records
from .spatial import SpatialIndex


NEAREST_HIT_MARGIN = 0.85  # a wall seen at a slant is nearer than the nearest gather hit on it
# Points left without records when a frame's record budget is spent get a small RT gather
# (zenith x azimuth cells) and W = 0, so the render cache recomputes them first.
FALLBACK_GATHER = (2, 4)


@dataclass
class ILVSettings:
    gather_m: int = 32             # zenith cells of a record's gather (eq. 5)
    gather_n: int = 64             # azimuth cells
    radius_scale: float = 1.0      # validity radius = radius_scale * d_avg (bounded, see records)
    min_radius: float = 0.002      # as a fraction of the scene's bounding-box diagonal
    max_radius: float = 0.25       # as a fraction of the scene's bounding-box diagonal
    min_radius_pixels: float = 4.0  # the radius is at least this many pixels of the current camera
    max_radius_pixels: float = 96.0  # ... and at most this many (limits the size of blotches)
    split_threshold: int = 64      # records per icosahedron face before it splits into 4
    seed_fraction: float = 0.005   # records at this share of random pixels before an image (section 2.1.2)
    round_fraction: float = 0.02   # share of the uncovered points that become records in a late round
    max_rounds: int = 40
    # Early rounds spread new records out: at most one per cell of a world grid whose cell size
    # starts at stratify_start * max_radius * diagonal and halves every round down to the smallest
    # radius (then rounds take round_fraction of what is left). Records placed at random without
    # this pile up: a round of 2 % of 262,144 pixels made records that overlapped 30-fold.
    stratify_start: float = 0.5
    use_gradient: bool = True      # extrapolate each record's irradiance with its gradient
    criteria: Criteria = field(default_factory=Criteria)


@dataclass
class Lookup:
    """Interpolation results for a batch of shading points."""

    count: np.ndarray        # valid records (diffuse part)
    weight: np.ndarray       # W: mean weight of the valid records (section 4.4), 0 when none
    irradiance: np.ndarray   # (n, 3) interpolated E
    caustic: np.ndarray      # (n, 3) interpolated caustic irradiance
    glossy_count: np.ndarray
    glossy: np.ndarray       # (n, 3) interpolated glossy radiance (see the module docstring)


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
    inv_r = 1.0 / R  # 0 for inf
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


class ILVCache:
    """Records + 5D structure + validity criteria for one scene (geometry, lights, materials)."""

    def __init__(self, ctx, rt_settings, settings: ILVSettings | None = None):
        self.ctx = ctx
        self.rt = rt_settings
        self.settings = settings or ILVSettings()
        bounds = ctx.scene.bounds()
        lo, hi = (np.zeros(3), np.ones(3)) if bounds is None else bounds
        self.diagonal = float(max(np.linalg.norm(np.asarray(hi) - np.asarray(lo)), 1e-6))
        self.origin = np.asarray(lo, np.float64) - 0.01 * self.diagonal
        self.lock = threading.RLock()
        self.camera = None
        self.frame = 0
        self.stats = {"records_created": 0, "records_reused": 0, "lookups": 0, "weight_sum": 0.0,
                      "gather_rays": 0}
        # records that lookups may still create (None: no limit). The viewport sets it before each
        # frame so that a frame with many uncovered points stays short; the points left over get
        # a small RT gather and W = 0 (see ``indirect``).
        self.record_budget = None
        # While a list, ``indirect`` makes no records: it files the uncovered points here and
        # shades them as over the budget; ``create_deferred`` makes their records later (the
        # viewport, in the background, while it prepares the next frame).
        self.deferred = None
        self.clear()

    # -- storage -------------------------------------------------------------------------
    def clear(self):
        with self.lock:
            self.records = Records()
            self.spatial = SpatialIndex(self.diagonal / 4096, self.origin)
            # leaves stay at least as wide as the S_dir cone (edge of a depth-d face ~ 63.4 / 2^d degrees)
            cone = float(np.degrees(np.arccos(np.clip(self.settings.criteria.s_dir, -1, 1))))
            depth = int(np.clip(np.floor(np.log2(63.43 / max(cone, 1e-3))), 0, 8))
            self.ico = Icosahedron(self.settings.split_threshold, max_depth=depth)
            self._sin_dir = float(np.sqrt(max(0.0, 1.0 - self.settings.criteria.s_dir ** 2)))
            # glossy records: positions x icosahedron leaf faces (the face is the index's channel);
            # (pair_rec, pair_face) lists which record is filed under which leaf
            self.glossy_index = SpatialIndex(self.diagonal / 4096, self.origin)
            self.pair_rec = np.zeros(0, np.int64)
            self.pair_face = np.zeros(0, np.int64)
            self.forgotten = 0  # records dropped by scene edits (``forget``)

    def __len__(self):
        return len(self.records)

    def forget(self, ids):
        """Drop records ``ids`` from the lookups (a scene edit reached them, see ``edits``). Their
        rows stay in the store with radius 0; ``forgotten`` counts them."""
        ids = np.unique(np.asarray(ids, np.int64))
        if len(ids) == 0:
            return
        with self.lock:
            self.spatial.remove(ids)
            if len(self.pair_rec):
                gone = np.isin(self.pair_rec, ids)
                if gone.any():
                    self.glossy_index.remove(ids)
                    self.pair_rec, self.pair_face = self.pair_rec[~gone], self.pair_face[~gone]
                    self.ico.count[:] = np.bincount(self.pair_face, minlength=len(self.ico.count))[:len(self.ico.count)]
            self.records.radius[ids] = 0.0
            self.forgotten += len(ids)

    def rebind(self, ctx, rt_settings):
        """Use the records with a new render context of the same scene (same fingerprint)."""
        self.ctx, self.rt = ctx, rt_settings

    def set_camera(self, camera):
        """The camera whose pixels bound the records' radii (section 4.2.1's radius in screen space)."""
        self.camera = camera

    def pixel_footprint(self, p, camera=None):
        """World-space size of one pixel of ``camera`` (default: the current one) at points p (inf
        without a camera)."""
        cam = self.camera if camera is None else camera
        if cam is None:
            return np.full(len(p), np.inf)
        per_unit = 2.0 / (abs(cam.projection_matrix[1, 1]) * cam.height)
        if cam.is_ortho:
            return np.full(len(p), per_unit)
        depth = -(np.c_[p, np.ones(len(p))] @ cam.view_matrix.T)[:, 2]
        return np.maximum(depth, 1e-6) * per_unit

    def _insert(self, fields):
        if "gradient" in fields and "irradiance" in fields:
            grad = np.linalg.norm(luminance_gradient(np.asarray(fields["gradient"], np.float32)), axis=1)
            fields = dict(fields, change_rate=grad / np.maximum(luminance(np.asarray(fields["irradiance"])), 1e-12))
        with self.lock:
            ids = self.records.append(**fields)
            self.spatial.insert(ids, fields["position"], fields["radius"])
            glossy = self.ctx.materials.spec_on[fields["material"]]
            if glossy.any():
                self._file_glossy(ids[glossy])
            return ids

    def _file_glossy(self, new_ids):
        """File glossy records under every icosahedron leaf their S_dir cone may overlap.

        A lookup then searches only the leaf of its own direction (section 4.2.2)
        without missing records across a face edge. Leaves past the split threshold
        split into four and their records are filed anew under the children.
        """
        new_ids = np.asarray(new_ids, np.int64)
        r_idx, faces = self.ico.faces_near(self.records.sigma[new_ids], self._sin_dir)
        self._add_pairs(new_ids[r_idx], faces)
        self._split_full_leaves()

    def _add_pairs(self, r_ids, faces):
        self.pair_rec = np.concatenate([self.pair_rec, r_ids])
        self.pair_face = np.concatenate([self.pair_face, faces])
        np.add.at(self.ico.count, faces, 1)
        rec = self.records
        self.glossy_index.insert(r_ids, rec.position[r_ids], rec.radius[r_ids], faces)

    def _split_full_leaves(self):
        """Split every full leaf, all of one round at once (one pass over the index per round)."""
        ico, rec = self.ico, self.records
        while True:
            full = np.nonzero((ico.count > ico.split_threshold) & (ico.children[:, 0] < 0)
                              & (ico.depth < ico.max_depth))[0]
            if len(full) == 0:
                return
            moving = np.isin(self.pair_face, full)
            members, old_face = self.pair_rec[moving], self.pair_face[moving]
            self.glossy_index.remove_pairs(members, old_face)
            self.pair_rec, self.pair_face = self.pair_rec[~moving], self.pair_face[~moving]
            ico.count[full] = 0
            kids = np.concatenate([ico.split(f) for f in full])
            uniq = np.unique(members)
            r_idx, near = ico.faces_near(rec.sigma[uniq], self._sin_dir)
            # file each moved record under the children of the faces it was in
            parent_ok = np.isin(near, kids)
            r_ids, near = uniq[r_idx[parent_ok]], near[parent_ok]
            was_in = set(zip(members.tolist(), old_face.tolist()))
            keep = np.fromiter(((int(r), int(ico.parent[f])) in was_in for r, f in zip(r_ids, near)), bool,
                               count=len(r_ids))
            self._add_pairs(r_ids[keep], near[keep])

    # -- record creation: the hemisphere gather of equation (5) ----------------------------
    def create(self, s: Surface, rng, cancel=None, camera=None):
        """Compute records at shading points ``s`` (seen from s.wo) and store them. Returns their ids.
        ``camera`` bounds their radii in pixels (default: ``set_camera``'s)."""
        st = self.settings
        M, N = st.gather_m, st.gather_n
        C = M * N
        n = len(s.p)
        if n == 0:
            return np.zeros(0, np.int64)
        out = {k: [] for k in ("irradiance", "caustic", "light_vector", "gradient", "d_avg", "d_min",
                               "glossy_magnitude", "wall")}
        step = max(1, self.rt.max_rays_per_batch // C)
        for a in range(0, n, step):
            b = min(n, a + step)
            self._gather_batch(s, a, b, M, N, rng, cancel, out)
        d_avg = np.concatenate(out["d_avg"])
        d_min = np.concatenate(out["d_min"])
        kappa = curvature(self.ctx, s.prim)
        with np.errstate(divide="ignore"):
            curv_limit = np.where(kappa > 0, np.arccos(st.criteria.s_curv) / kappa, np.inf)
        radius = np.minimum(st.radius_scale * d_avg, curv_limit)
        px = self.pixel_footprint(s.p, camera)
        lo = st.min_radius * self.diagonal + np.where(np.isfinite(px), st.min_radius_pixels * px, 0.0)
        hi = np.minimum(st.max_radius * self.diagonal, np.where(np.isfinite(px), st.max_radius_pixels * px, np.inf))
        radius = np.clip(radius, lo, hi)
        # Never reach across the nearest surface the gather saw (thin walls): the radius stays
        # within that distance (with a margin: a wall seen at a slant is nearer than its hit),
        # except where the minimum radius wins; there the lookup's half-space test against the
        # plane of the nearest surface (criteria.spatial_weight) keeps records on their side.
        radius = np.minimum(radius, np.maximum(NEAREST_HIT_MARGIN * d_min, lo))
        d_avg = np.clip(np.where(np.isfinite(d_avg), d_avg, radius), radius, None)
        fields = {
            "position": s.p, "normal": s.ns, "sigma": s.wo,
            "light_vector": np.concatenate(out["light_vector"]),
            "irradiance": np.concatenate(out["irradiance"]),
            "gradient": np.concatenate(out["gradient"]),
            "caustic": np.concatenate(out["caustic"]),
            "glossy_magnitude": np.concatenate(out["glossy_magnitude"]),
            "wall": np.concatenate(out["wall"]),
            "d_avg": d_avg, "radius": radius, "curvature": kappa, "material": s.mat,
            "created": np.full(n, self.frame, np.int32), "uses": np.zeros(n, np.int32),
        }
        ids = self._insert(fields)
        with self.lock:
            self.stats["records_created"] += n
            self.stats["gather_rays"] += n * C
        return ids

    def _gather_batch(self, s, a, b, M, N, rng, cancel, out):
        ctx, C, k = self.ctx, M * N, b - a
        ns, ng, p, mat = s.ns[a:b], s.ng[a:b], s.p[a:b], s.mat[a:b]
        t, bt = orthonormal_basis(ns)
        j = np.repeat(np.arange(M), N)[None, :]
        kk = np.tile(np.arange(N), M)[None, :]
        u1 = ((j + rng.random((k, C))) / M).ravel()
        u2 = ((kk + rng.random((k, C))) / N).ravel()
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
        li, lc = continue_paths(ctx, self.rt, offset_origin(p[rep[vi]], ng[rep[vi]], wi[vi]), wi[vi], rng, cancel,
                                first_hit=first, first_prim=first_prim)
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
        Dn = np.linalg.norm(D, axis=1, keepdims=True)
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
        glossy = self.ctx.materials.spec_on[mat]
        if glossy.any():
            Mg[glossy], D[glossy] = self._glossy_magnitude(s, a, np.nonzero(glossy)[0], M, N, rng, cancel)
        out["irradiance"].append(E)
        out["caustic"].append(Ec)
        out["light_vector"].append(D)
        out["gradient"].append(G.astype(np.float32))
        out["d_avg"].append(d_avg)
        out["d_min"].append(d_min)
        out["glossy_magnitude"].append(Mg)
        out["wall"].append(wall.astype(np.float32))

    def _glossy_magnitude(self, s, a, gi, M, N, rng, cancel):
        """The glossy lobe's light vector: (M, D) with D = the lobe-weighted mean incoming direction
        (equation 2 with the BRDF of the lobe inside the integral) and M from equation (3),
        M = L_g(B, sigma) / (f_g(D -> sigma) cos(n, D)).

        Weighting D by the lobe keeps it inside the lobe, where f_g(D -> sigma) is large: with
        the plain equation (2) direction a glossy M is the quotient of two small numbers.
        """
        ctx, C = self.ctx, M * N
        g = a + gi
        rep = np.repeat(g, C)
        j = np.repeat(np.arange(M), N)[None, :]
        kk = np.tile(np.arange(N), M)[None, :]
        u1 = ((j + rng.random((len(g), C))) / M).ravel()
        u2 = ((kk + rng.random((len(g), C))) / N).ravel()
        wi, w, valid = bsdf.sample_glossy(ctx.materials, s.mat[rep], s.ns[rep], s.wo[rep], u1, u2)
        valid &= dot(s.ng[rep], wi) > 0
        vi = np.nonzero(valid)[0]
        li, lc = continue_paths(ctx, self.rt, offset_origin(s.p[rep[vi]], s.ng[rep[vi]], wi[vi]), wi[vi], rng, cancel)
        val = np.zeros((len(rep), 3), np.float32)
        val[vi] = w[vi] * (li + lc)
        Lg = val.reshape(len(g), C, 3).mean(axis=1)
        D = (luminance(val)[:, None] * wi).reshape(len(g), C, 3).sum(axis=1)
        Dn = np.linalg.norm(D, axis=1, keepdims=True)
        reflect = 2.0 * dot(s.wo[g], s.ns[g])[:, None] * s.ns[g] - s.wo[g]
        D = np.where(Dn > 1e-12, D / np.maximum(Dn, 1e-30), reflect).astype(np.float32)
        fD = bsdf.glossy_value(ctx.materials, s.mat[g], s.ns[g], s.wo[g], D)
        Mg = np.where(luminance(fD)[:, None] > 1e-8, Lg / np.maximum(fD, 1e-8), 0.0)
        return Mg, D

    # -- lookups (section 4.2) -------------------------------------------------------------
    def lookup(self, s: Surface) -> Lookup:
        n = len(s.p)
        rec = self.records
        result = Lookup(np.zeros(n, np.int64), np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)),
                        np.zeros(n, np.int64), np.zeros((n, 3), np.float32))
        # irradiance only where the material has a diffuse lobe (a pure metal needs only the 5D lookup)
        di = np.nonzero(self._needs_irradiance(s.mat))[0]
        # the irradiance lookup runs outside the lock, on a snapshot of the index (the shading
        # threads would otherwise take turns here); records are only appended, so the ones the
        # snapshot names stay as they are while another thread inserts
        with self.lock:
            spatial = self.spatial.snapshot()
        if jit.enabled() and len(di):
            used = self._lookup_irradiance_compiled(spatial, s, di, result)
        else:
            used = self._lookup_irradiance(spatial, s, di, result)
        with self.lock:
            rec.uses[:len(used)] += used
            glossy = self.ctx.materials.spec_on[s.mat]
            if glossy.any() and len(self.glossy_index):
                self._lookup_glossy(s, np.nonzero(glossy)[0], result)
        return result

    def _lookup_irradiance(self, spatial, s, di, result):
        """The diffuse part of ``lookup`` at the points ``di``: E and Ec interpolated from the valid
        records, their count and W. Returns the number of uses of each record."""
        n = len(s.p)
        crit = self.settings.criteria
        rec = self.records
        q, r = spatial.contains(s.p[di])
        qi = di[q]
        w = spatial_weight_rate(crit, np.take(s.p, qi, axis=0), np.take(s.ns, qi, axis=0),
                                np.take(rec.position, r, axis=0), np.take(rec.normal, r, axis=0), rec.radius[r],
                                rec.change_rate[r], np.take(rec.wall, r, axis=0))
        keep = w > 0
        qi, r, w = qi[keep], r[keep], w[keep]
        e = rec.irradiance[r]
        if self.settings.use_gradient:
            delta = (s.p[qi] - rec.position[r]).astype(np.float32)
            e = np.maximum(e + np.einsum("kcx,kx->kc", rec.gradient[r], delta), 0.0)
        ec = rec.caustic[r]
        count = np.bincount(qi, minlength=n)
        wsum = np.bincount(qi, weights=w, minlength=n)
        safe = np.maximum(wsum, 1e-30)[:, None]
        result.irradiance = np.stack([np.bincount(qi, weights=w * e[:, c], minlength=n) for c in range(3)], 1) / safe
        result.caustic = np.stack([np.bincount(qi, weights=w * ec[:, c], minlength=n) for c in range(3)], 1) / safe
        result.count = count
        result.weight = np.where(count > 0, wsum / np.maximum(count, 1), 0.0)
        return np.bincount(r).astype(np.int32)

    def _lookup_irradiance_compiled(self, spatial, s, di, result):
        """``_lookup_irradiance`` in one compiled pass: the containment search of every level and
        table, the weights and the sums per point, without the pairs in between."""
        crit = self.settings.criteria
        rec = self.records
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
                           rec.gradient, rec.caustic, bool(self.settings.use_gradient), np.float32(crit.s_curv),
                           np.float32(crit.irradiance_change), np.float32(crit.front_tolerance),
                           e_sum, c_sum, w_sum, count, used)
        safe = np.maximum(w_sum, 1e-30)[:, None]
        result.irradiance[di] = e_sum / safe
        result.caustic[di] = c_sum / safe
        result.count[di] = count
        result.weight[di] = np.where(count > 0, w_sum / np.maximum(count, 1), 0.0)
        return used

    def _needs_irradiance(self, mat):
        return luminance(self.ctx.materials.kd[mat]) > 0

    def _lookup_glossy(self, s, gi, result):
        crit = self.settings.criteria
        rec = self.records
        faces = self.ico.leaf_of(s.wo[gi])
        q, r = self.glossy_index.contains(s.p[gi], faces)
        sel = gi[q]
        same = rec.material[r] == s.mat[sel]
        q, r, sel = q[same], r[same], sel[same]
        w = spatial_weight_rate(crit, s.p[sel], s.ns[sel], rec.position[r], rec.normal[r], rec.radius[r],
                                rec.change_rate[r], rec.wall[r])
        w = w * directional_weight(crit, s.wo[sel], rec.sigma[r])
        keep = w > 0
        q, r, w = q[keep], r[keep], w[keep]
        m = len(gi)
        sel = gi[q]
        # each record's light vector (D_i, M_i) evaluated at its own normal and direction sigma_i
        # gives the glossy radiance it measured; the directional weight keeps sigma_i within S_dir
        # of omega. (Evaluating it at omega instead, as one virtual light, is exact only for a
        # point-like source: for light from extended surfaces it darkens highlights; the glossy
        # test scene showed -40 %.)
        f = bsdf.glossy_value(self.ctx.materials, rec.material[r], rec.normal[r], rec.sigma[r], rec.light_vector[r])
        lg = rec.glossy_magnitude[r] * f
        count = np.bincount(q, minlength=m)
        wsum = np.maximum(np.bincount(q, weights=w, minlength=m), 1e-30)[:, None]
        G = np.stack([np.bincount(q, weights=w * lg[:, c], minlength=m) for c in range(3)], 1)
        result.glossy_count[gi] = count
        result.glossy[gi] = G / wsum
        only = ~self._needs_irradiance(s.mat[gi])  # W of pure glossy points: their glossy records' weight
        if only.any():
            g_only = gi[only]
            result.weight[g_only] = np.where(count[only] > 0, wsum[only, 0] / np.maximum(count[only], 1), 0.0)

    def covered(self, s: Surface, look: Lookup):
        need = self.settings.criteria.min_records
        ok = (look.count >= need) | ~self._needs_irradiance(s.mat)
        glossy = self.ctx.materials.spec_on[s.mat]
        return ok & (~glossy | (look.glossy_count >= need))

    # -- the indirect component for the integrator ---------------------------------------
    def radiance(self, s: Surface, look: Lookup):
        """(Lind, Lcaust) at shading points from their lookups."""
        kd = self.ctx.materials.kd[s.mat]
        lind = kd / np.pi * look.irradiance
        lcaus = kd / np.pi * look.caustic
        lind = lind + look.glossy
        return lind.astype(np.float32), lcaus.astype(np.float32)

    def indirect(self, s: Surface, sample, rng, cancel=None):
        """(Lind, Lcaust, W) for shading points, creating records where too few are valid (figure 2)."""
        n = len(s.p)
        look = self.lookup(s)
        todo = np.nonzero(~self.covered(s, look))[0]
        if len(todo) and self.deferred is not None:
            with self.lock:
                self.deferred.append(subset_of(s, todo))
        else:
            todo = self._cover(s, look, todo, rng, cancel, self._take_from_budget)
        with self.lock:
            self.stats["lookups"] += n
            self.stats["records_reused"] += int((look.count > 0).sum())
            self.stats["weight_sum"] += float(look.weight.sum())
        lind, lcaus = self.radiance(s, look)
        weight = look.weight
        if len(todo):  # over this frame's record budget, or left to later: ``record_budget``, ``deferred``
            weight = weight.copy()
            weight[todo] = 0.0
            # points with no valid record at all (diffuse or glossy part) get the RT gather
            glossy = self.ctx.materials.spec_on[s.mat[todo]]
            none = todo[((look.count[todo] == 0) & self._needs_irradiance(s.mat[todo]))
                        | (glossy & (look.glossy_count[todo] == 0))]
            if len(none):
                sub = subset_of(s, none)
                u1, u2 = gather_cells(self.rt.with_(gather_m=FALLBACK_GATHER[0], gather_n=FALLBACK_GATHER[1]),
                                      np.zeros(len(none), np.int64), 1, rng)
                fl, fc = indirect_gather(self.ctx, self.rt, sub, u1, u2, rng, cancel)
                lind, lcaus = lind.copy(), lcaus.copy()
                lind[none], lcaus[none] = fl, fc
        return lind, lcaus, weight

    def _cover(self, s, look, todo, rng, cancel, take, camera=None):
        """Figure 2's rounds: records at the uncovered points ``todo`` of ``s`` until each has enough
        valid ones (``look`` is updated), as many as ``take(k)`` allows of the k each round wants.
        Returns the points still uncovered."""
        rounds = 0
        while len(todo):
            if cancel is not None and cancel():
                raise Cancelled()
            rounds += 1
            if rounds >= self.settings.max_rounds:
                pick = todo
            else:
                pick = self._pick_round(s.p, todo, rounds - 1, rng)
            allow = take(len(pick))
            if allow == 0:
                break
            if allow < len(pick):
                pick = rng.permutation(pick)[:allow]
            self.create(subset_of(s, np.sort(pick)), rng, cancel, camera)
            sub = subset_of(s, todo)
            new_look = self.lookup(sub)
            _assign(look, todo, new_look)
            todo = todo[~self.covered(sub, new_look)]
        return todo

    def _take_from_budget(self, k):
        """How many of k new records this frame's ``record_budget`` still allows (shared by the threads)."""
        if self.record_budget is None:
            return k
        with self.lock:
            allow = int(min(k, max(self.record_budget, 0)))
            self.record_budget -= allow
        return allow

    def create_deferred(self, pending, rng, camera=None, budget=None, cancel=None, stop=None, batch=None):
        """The records ``indirect`` left to later (the points it filed in ``deferred``): figure 2's
        rounds over all of them at once, at most ``budget`` records (None: no limit), their radii
        bounded by ``camera``'s pixels. Returns the number made.

        ``stop`` (a ``threading.Event``, optional) ends the work early: it is read before each
        ``create`` call, which makes at most ``batch`` records (None: no limit), so stopping waits
        for one batch at most. The points left over keep W = 0 from their frame: the render cache
        samples them again first, and they come back here if still uncovered.

        The points are put in a fixed order first (by position), so the records do not depend on
        which shading thread filed its points first."""
        pending = [p for p in pending if len(p.p)]
        if not pending:
            return 0
        s = concat_surfaces(pending)
        order = np.lexsort(np.asarray(s.p, np.float64).T[::-1])
        s = subset_of(s, order)
        look = self.lookup(s)
        todo = np.nonzero(~self.covered(s, look))[0]
        before = self.stats["records_created"]
        left = [np.inf if budget is None else int(budget)]
        most = np.inf if batch is None else int(batch)

        def take(k):
            if stop is not None and stop.is_set():
                return 0
            allow = int(min(k, max(left[0], 0), most))
            left[0] -= allow
            return allow

        self._cover(s, look, todo, rng, cancel, take, camera)
        return self.stats["records_created"] - before

    def _pick_round(self, p, todo, round_index, rng):
        """The uncovered points ``todo`` that become records in round ``round_index``.

        Early rounds: one random point per occupied cell of a world grid (cell size halving
        each round), so that records made in one batch do not pile onto each other before
        the coverage test can see them. Late rounds: a random share of what is left.
        """
        st = self.settings
        h = st.stratify_start * st.max_radius * self.diagonal * 0.5 ** round_index
        if h < st.min_radius * self.diagonal:
            k = max(8, int(np.ceil(st.round_fraction * len(todo))))
            return rng.permutation(todo)[:k]
        return _one_per_cell(p[todo] - self.origin, h, rng, todo)

    def seed(self, camera, fraction, rng, cancel=None):
        """Section 2.1.2: records at a random set of pixels before the image, so no scan-line bias."""
        from ..camera import generate_rays  # noqa: PLC0415
        from ..integrator import COMPONENTS, camera_chain  # noqa: PLC0415

        n = max(1, int(fraction * camera.width * camera.height))
        px = rng.integers(0, camera.width, n)
        py = rng.integers(0, camera.height, n)
        o, d = generate_rays(camera, px + rng.random(n), py + rng.random(n))
        scratch = {c: np.zeros((n, 3)) for c in COMPONENTS}
        sp = camera_chain(self.ctx, self.rt, o, d, np.arange(n), np.zeros(n, np.int64),
                             np.ones(n, np.float32), scratch, rng, cancel)
        if len(sp.pixel):
            look = self.lookup(sp.surface)
            need = np.nonzero(~self.covered(sp.surface, look))[0]
            if len(need):  # spread out like a first round (see _pick_round)
                need = np.sort(self._pick_round(sp.surface.p, need, 0, rng))
                self.create(subset_of(sp.surface, need), rng, cancel)

    def summary(self):
        st = dict(self.stats)
        st["records"] = len(self.records)
        st["bytes_per_record"] = self.records.nbytes // max(len(self.records), 1)
        st["mean_weight"] = st["weight_sum"] / max(st["lookups"], 1)
        st["icosahedron_faces"] = self.ico.face_count
        return st


def luminance_gradient(grad):
    """(k, 3, 3) RGB x xyz gradients -> (k, 3) luminance gradients."""
    return np.einsum("c,kcx->kx", np.array([0.2126, 0.7152, 0.0722], grad.dtype), grad)


def _one_per_cell(p, h, rng, ids):
    """``ids`` of one random point per occupied cell of size ``h`` (points p relative to the grid origin)."""
    ijk = np.floor(np.asarray(p, np.float64) / h).astype(np.int64) & ((1 << 21) - 1)
    key = (ijk[:, 0] << 42) | (ijk[:, 1] << 21) | ijk[:, 2]
    order = rng.permutation(len(ids))
    _, first = np.unique(key[order], return_index=True)
    return np.asarray(ids)[order[first]]


def _assign(look, rows, new):
    for name in ("count", "weight", "irradiance", "caustic", "glossy_count", "glossy"):
        getattr(look, name)[rows] = getattr(new, name)


@jit.kernel
def _irradiance_kernel(p, a_pos, a_nrm, h0, levels, keys0, ids0, sph0, keys1, ids1, sph1, b_pos, b_nrm, b_radius,
                       b_rate, b_wall, b_e, b_grad, b_caus, use_gradient, s_curv, irradiance_change, front_tolerance,
                       e_sum, c_sum, w_sum, count, used):
    """For each point (``p`` relative to the index's origin; ``a_pos``, ``a_nrm`` in world space):
    the records whose spheres contain it (each level's cell, in both tables), their weights w_B,
    and the sums of w, w E (extrapolated by the gradient) and w Ec over the valid ones. The
    records are met in the numpy form's order (level, table, entry), so the sums add up alike.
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
