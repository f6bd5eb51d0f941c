"""The caustic cache: caustic light vectors from photons (paper section 2.1: the CLV of the
decomposition L = Le + Lspec + Ldir + Lind + Lcaust, left to future work there).

The photons (``photons.py``) are view independent: the cache keeps them across camera moves and
grows by passes. At a point x with normal n the caustic irradiance is a density estimate over the
photons p within a radius r on the same surface (normals within 45 degrees, the plane within r/4),
with the Epanechnikov kernel (Silverman's; smoother than a disk, still compact):

    E_c(x) = sum_p Phi_p K(|x - x_p|),     K(d) = 2 / (pi r^2) (1 - d^2 / r^2)

and its light-vector form is (E_c, D_c), D_c the luminance-weighted mean of the photons' incoming
directions, so a receiver shades it as the ILV records' light vectors are shaded (equations 2-3):

    Lcaust(x, w_o) = kd / pi E_c + f_glossy(w_o, D_c) / cos(D_c) E_c

The radius shrinks with the photons shot, as progressive photon mapping's does (Hachisuka et al.
2008; Knaus and Zwicker 2011): the first pass sets r_1 so that a disk of it holds ``PHOTONS_IN_RADIUS``
photons where they land (their density over the area their grid cells cover), and after N photons

    r(N)^2 = r_1^2 (N / N_1)^(alpha - 1),  alpha = 2/3

so bias and noise both vanish as passes are added. The grid that finds the photons has cells of
the radius (27 cells around a point hold every photon within r). Where photons pile up (the focus
of a glass ball gathers most of them into a spot) a radius that fits the mean density would hold
thousands: the grid has ``LEVELS`` levels, each with cells 1/``LEVEL_STEP`` the size of the one
above, and a point uses the coarsest level whose cell around it holds at most ``CELL_LIMIT``
photons (growing with the passes as N^alpha, as the photons within r(N) do at a fixed density), with
the radius scaled as the cells: an adaptive kernel in steps, sharper where the caustic is bright,
with a bounded cost per point.

Paths reach caustics at later vertices too (a gather ray of eq. 5 that hits a floor lit through
glass: millions of vertices a render). There the cache answers from a table of cells (of twice
the radius, one entry per cell and side, the side being the dominant axis of the photons' normal):
the flux that landed in the cell over the mean area a plane of that normal cuts from a cube of side
h, h^2 / (|n_x| + |n_y| + |n_z|) (Cauchy's formula: the cube's volume over its width along n),
shaded as diffuse. One table lookup where a full estimate searches 27 cells.
"""
from __future__ import annotations

import threading
import time

import numpy as np

from .. import jit
from .. import materials as bsdf
from ..sampling import luminance
from . import photons as shots

PHOTONS_IN_RADIUS = 64     # photons within the first pass's radius where they land
ALPHA = 2.0 / 3.0          # progressive photon mapping's radius reduction
MAX_PHOTONS = 4_000_000    # stored photons at most (64 bytes each: 256 MB); further passes stop
SAME_SURFACE_COS = 0.7     # a photon counts where its surface's normal is within 45 degrees ...
PLANE_TOLERANCE = 0.25     # ... and it lies within this share of r of the point's tangent plane
LEVELS = 6                 # grid levels (see the module docstring)
LEVEL_STEP = 2             # each level's cells are this much smaller than the one above's
CELL_LIMIT = PHOTONS_IN_RADIUS  # a point's cell holding more photons (after one pass): the next finer level
TABLE_CELL = 2.0           # the later vertices' table: cells of this many radii


class CausticCache:
    """Photons of the scene's caustics and their density estimate (see the module docstring).

    ``passes`` photon passes shot, ``shot`` photons emitted in all, ``photons`` the stored ones.
    Thread-safe: ``refine`` swaps in a new grid; ``estimate`` reads one grid throughout."""

    def __init__(self, ctx, st, seed=0):
        self.ctx = ctx
        self.st = st
        self.target = shots.Target.of(ctx)
        self.photons = shots.Photons.empty()
        self.shot = 0
        self.passes = 0
        self.r1 = None
        self.n1 = None
        self.seconds = 0.0
        self._grid = None
        self._table = None  # (sorted keys, E per key, cell size): the later vertices' cells
        self._lock = threading.Lock()
        self._rng = np.random.default_rng([int(seed), 31])

    @staticmethod
    def needed(ctx):
        """Whether a scene has caustics to cache: delta triangles and a light photons can leave."""
        return shots.Target.of(ctx) is not None and bool(shots.shootable(ctx))

    @property
    def radius(self):
        if self.r1 is None:
            return 0.0
        return float(self.r1 * (self.shot / self.n1) ** (0.5 * (ALPHA - 1.0)))

    @property
    def nbytes(self):
        grid = 0 if self._grid is None else self._grid[0].nbytes + self._grid[1].nbytes
        table = 0 if self._table is None else self._table[0].nbytes + self._table[1].nbytes
        return len(self.photons) * (4 * 3 * 4 + 3 * 2) + grid + table

    def refine(self, count):
        """Shoot one pass of ``count`` photons, store what lands, shrink the radius, rebuild the grid."""
        t0 = time.perf_counter()
        if self.target is None or len(self.photons) >= MAX_PHOTONS:
            return 0
        new = shots.shoot(self.ctx, self.st, int(count), self.target, self._rng)
        with self._lock:
            # the flux of each pass is a full estimate: passes average (each photon weighs 1 / passes)
            k = self.passes
            old = self.photons
            if k:
                old = shots.Photons(old.position, old.normal, old.direction, old.power * (k / (k + 1.0)), old.events)
            new = shots.Photons(new.position, new.normal, new.direction, new.power / (k + 1.0), new.events)
            self.photons = shots.Photons.concat([old, new])
            self.shot += int(count)
            self.passes += 1
            if self.r1 is None and len(new):
                self.r1, self.n1 = _first_radius(new.position, self.ctx), self.shot
            if self.r1 is not None:
                self._grid = _build_grid(self.photons.position, self.radius)
                self._table = _build_table(self.photons, TABLE_CELL * self.radius)
        self.seconds += time.perf_counter() - t0
        return len(new)

    def estimate(self, p, n, budget=None):
        """(E_c, D_c) at points ``p`` with normals ``n`` (facing the side they are seen from):
        the caustic irradiance (n, 3) and the photons' mean incoming direction (n, 3; 0 where none).
        ``budget`` (optional, (n, 3)): the delta events (all, reflections, refractions) the paths
        of each point may still take (``budget_of``); photons whose chain takes more do not count."""
        m = len(p)
        if budget is None:
            budget = np.full((m, 3), np.iinfo(np.int16).max, np.int32)
        e = np.zeros((m, 3), np.float32)
        dsum = np.zeros((m, 3), np.float32)
        grid = self._grid
        if grid is None or m == 0:
            return e, dsum
        keys, order, origin, hs = grid
        ph = self.photons
        _estimate_kernel(np.ascontiguousarray(p, np.float32), np.ascontiguousarray(n, np.float32), keys, order,
                         ph.position, ph.normal, ph.direction, ph.power, ph.events,
                         np.ascontiguousarray(budget, np.int32), origin, hs, self.cell_limit,
                         np.float32(SAME_SURFACE_COS), np.float32(PLANE_TOLERANCE), e, dsum)
        length = np.linalg.norm(dsum, axis=1)
        return e, np.where(length[:, None] > 0, dsum / np.maximum(length, 1e-30)[:, None], 0.0).astype(np.float32)

    @property
    def cell_limit(self):
        """The photons a point's cell may hold at its level (``CELL_LIMIT`` after one pass, x (N / N_1)^alpha)."""
        if self.n1 is None:
            return CELL_LIMIT
        return int(round(CELL_LIMIT * (self.shot / self.n1) ** ALPHA))

    def radius_at(self, p):
        """(n,) the kernel radius ``estimate`` uses at points ``p``: its grid level's cell size."""
        p = np.asarray(p, np.float32).reshape(-1, 3)
        if self._grid is None:
            return np.zeros(len(p), np.float32)
        keys, _, origin, hs = self._grid
        out = np.full(len(p), hs[-1], np.float32)
        todo = np.arange(len(p))
        for lv in range(len(hs) - 1):
            ijk = np.floor((p[todo] - origin) / hs[lv]).astype(np.int64)
            k = _cell_key(ijk[:, 0], ijk[:, 1], ijk[:, 2])
            count = np.searchsorted(keys[lv], k, side="right") - np.searchsorted(keys[lv], k)
            fit = count <= self.cell_limit
            out[todo[fit]] = hs[lv]
            todo = todo[~fit]
        return out

    def secondary(self, s):
        """Lcaust (n, 3) at later path vertices ``s``: kd / pi times the irradiance of the table's
        cell and side of each point (module docstring); 0 where no photon landed there."""
        m = len(s.p)
        table = self._table
        if table is None or m == 0:
            return np.zeros((m, 3), np.float32)
        keys, values, origin, h = table
        q = _table_keys(np.asarray(s.p, np.float32), np.asarray(s.ng, np.float32), origin, h)
        i = np.minimum(np.searchsorted(keys, q), len(keys) - 1)
        e = np.where((keys[i] == q)[:, None], values[i], 0.0)
        tab, rows = s.lobes(self.ctx.materials)
        return (tab.kd[rows] / np.pi * e).astype(np.float32)

    def budget_of(self, chain):
        """(n, 3) the delta events (all, reflections, refractions) that Cycles' bounce limits
        leave the paths from shading points whose camera chain took ``chain`` (``Surface.chain``):
        the point's own bounce, then one vertex per event, each within the limits (a photon's
        event nearest the light leads to the light only: its vertex counts in the total alone)."""
        st = self.st
        chain = np.asarray(chain, np.int32)
        return np.stack([st.max_bounces - chain[:, 0], st.glossy_bounces - chain[:, 1],
                         st.transmission_bounces - chain[:, 2]], axis=1)

    def radiance(self, s):
        """Lcaust (n, 3) at the shading points ``s`` (a ``Surface``), in the light-vector form; at
        points seen through mirrors or glass only the photons their bounce limits allow count."""
        if len(s.p) == 0 or self._grid is None:
            return np.zeros((len(s.p), 3), np.float32)
        e, d = self.estimate(s.p, s.ng, None if s.chain is None else self.budget_of(s.chain))
        tab, rows = s.lobes(self.ctx.materials)
        out = tab.kd[rows] / np.pi * e
        glossy = tab.spec_on[rows] & (luminance(e) > 0)
        if glossy.any():
            i = np.nonzero(glossy)[0]
            cos_d = np.einsum("ij,ij->i", s.ns[i], d[i])
            f = bsdf.glossy_value(tab, rows[i], s.ns[i], s.wo[i], d[i])  # f cos
            out[i] += f / np.maximum(cos_d, 1e-3)[:, None] * e[i] * (cos_d > 0)[:, None]
        return out.astype(np.float32)

    def summary(self):
        return {"caustic_photons": int(len(self.photons)), "caustic_photons_shot": int(self.shot),
                "caustic_passes": int(self.passes), "caustic_radius": self.radius,
                "caustic_seconds": self.seconds, "caustic_bytes": int(self.nbytes)}


def _first_radius(pos, ctx):
    """r_1: the radius whose disk holds ``PHOTONS_IN_RADIUS`` photons at their mean density, the
    density being the photons over the area of the grid cells they occupy (cells of 1/256 of the
    scene's diagonal, a cell's area taken as its face)."""
    bounds = ctx.scene.bounds()
    lo, hi = bounds if bounds is not None else (pos.min(axis=0), pos.max(axis=0))
    diag = float(np.linalg.norm(np.asarray(hi, np.float64) - np.asarray(lo, np.float64)))
    h = max(diag / 256.0, 1e-9)
    cells = np.unique(np.floor((pos - np.asarray(lo, np.float32)) / h).astype(np.int64), axis=0)
    area = len(cells) * h * h
    density = len(pos) / max(area, 1e-30)
    r = np.sqrt(PHOTONS_IN_RADIUS / (np.pi * density))
    return float(np.clip(r, 1e-4 * diag, 0.05 * diag))


def _table_keys(pos, nrm, origin, h):
    """The table's key of each point: its cell (20 bits an axis) and its side (the dominant axis of
    the normal and its sign: 3 bits)."""
    ijk = np.floor((pos - origin) / np.float32(h)).astype(np.int64) & 0xFFFFF
    axis = np.argmax(np.abs(nrm), axis=1)
    side = axis * 2 + (np.take_along_axis(nrm, axis[:, None], axis=1)[:, 0] < 0)
    return (ijk[:, 0] << 43) | (ijk[:, 1] << 23) | (ijk[:, 2] << 3) | side.astype(np.int64)


def _build_table(ph, h):
    """(sorted keys, irradiance (k, 3), origin, h): each cell and side's flux over the mean area a
    plane of the photons' mean normal cuts from the cell (module docstring)."""
    if len(ph) == 0 or h <= 0:
        return None
    # half a cell off the lowest photons: the plane they often lie on (a floor) is mid-cell, not on
    # a boundary where rounding put its photons and the points looking them up in either layer
    origin = ph.position.min(axis=0).astype(np.float32) - np.float32(1.5 * h)
    keys = _table_keys(ph.position, ph.normal, origin, h)
    ukeys, inv = np.unique(keys, return_inverse=True)
    flux = np.zeros((len(ukeys), 3))
    nsum = np.zeros((len(ukeys), 3))
    np.add.at(flux, inv, ph.power.astype(np.float64))
    np.add.at(nsum, inv, ph.normal.astype(np.float64))
    nrm = nsum / np.maximum(np.linalg.norm(nsum, axis=1), 1e-30)[:, None]
    area = h * h / np.maximum(np.abs(nrm).sum(axis=1), 1.0)
    return ukeys, (flux / area[:, None]).astype(np.float32), origin, float(h)


def _cell_key(ix, iy, iz):
    return ((ix & 0x1FFFFF) << 42) | ((iy & 0x1FFFFF) << 21) | (iz & 0x1FFFFF)


def _build_grid(pos, h):
    """(keys (L, n), photon order (L, n), origin, cell sizes (L,)): hash grids of the photons at
    ``LEVELS`` cell sizes h, h / LEVEL_STEP, ... (each level's keys sorted; the radius at a level
    is its cell size)."""
    if len(pos) == 0:
        return None
    origin = pos.min(axis=0).astype(np.float32) - np.float32(2 * h)
    hs = (h / LEVEL_STEP ** np.arange(LEVELS)).astype(np.float32)
    keys = np.empty((LEVELS, len(pos)), np.int64)
    order = np.empty((LEVELS, len(pos)), np.int64)
    for lv, hl in enumerate(hs):
        ijk = np.floor((pos - origin) / hl).astype(np.int64)
        k = _cell_key(ijk[:, 0], ijk[:, 1], ijk[:, 2])
        o = np.argsort(k, kind="stable")
        keys[lv], order[lv] = k[o], o
    return keys, order, origin, hs


@jit.helper
def _level(keys, origin, hs, limit, px, py, pz):
    """The coarsest grid level whose cell around (px, py, pz) holds at most ``limit`` photons, and
    that cell's integer coordinates there."""
    mask = (1 << 21) - 1
    lv = 0
    while True:
        h = hs[lv]
        cx = int(np.floor((px - origin[0]) / h))
        cy = int(np.floor((py - origin[1]) / h))
        cz = int(np.floor((pz - origin[2]) / h))
        if lv == hs.shape[0] - 1:
            return lv, cx, cy, cz
        key = ((cx & mask) << 42) | ((cy & mask) << 21) | (cz & mask)
        row = keys[lv]
        count = np.searchsorted(row, key, side="right") - np.searchsorted(row, key)
        if count <= limit:
            return lv, cx, cy, cz
        lv += 1


@jit.kernel
def _estimate_kernel(p, n, keys, order, ph_p, ph_n, ph_d, ph_w, ph_ev, budget, origin, hs, limit, same_cos, plane_tol,
                     e, dsum):
    """E_c and the luminance-weighted sum of incoming directions at each point (module docstring),
    at each point's grid level (its radius that level's cell size), over the photons whose delta
    events (``ph_ev``) fit the point's ``budget``."""
    mask = (1 << 21) - 1
    for i in range(p.shape[0]):
        px, py, pz = p[i, 0], p[i, 1], p[i, 2]
        nx, ny, nz = n[i, 0], n[i, 1], n[i, 2]
        lv, cx, cy, cz = _level(keys, origin, hs, limit, px, py, pz)
        r = hs[lv]
        r2 = r * r
        norm = np.float32(2.0) / (np.float32(np.pi) * r2)
        row, idx = keys[lv], order[lv]
        er, eg, eb = np.float32(0.0), np.float32(0.0), np.float32(0.0)
        sx, sy, sz = np.float32(0.0), np.float32(0.0), np.float32(0.0)
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                for dz in range(-1, 2):
                    key = (((cx + dx) & mask) << 42) | (((cy + dy) & mask) << 21) | ((cz + dz) & mask)
                    a = np.searchsorted(row, key)
                    while a < row.shape[0] and row[a] == key:
                        k = idx[a]
                        a += 1
                        ox, oy, oz = ph_p[k, 0] - px, ph_p[k, 1] - py, ph_p[k, 2] - pz
                        d2 = ox * ox + oy * oy + oz * oz
                        if d2 >= r2:
                            continue
                        if ph_n[k, 0] * nx + ph_n[k, 1] * ny + ph_n[k, 2] * nz < same_cos:
                            continue
                        if abs(ox * nx + oy * ny + oz * nz) > plane_tol * r:
                            continue
                        if ph_ev[k, 0] > budget[i, 0] or ph_ev[k, 1] > budget[i, 1] or ph_ev[k, 2] > budget[i, 2]:
                            continue
                        w = norm * (np.float32(1.0) - d2 / r2)
                        wr, wg, wb = w * ph_w[k, 0], w * ph_w[k, 1], w * ph_w[k, 2]
                        er += wr
                        eg += wg
                        eb += wb
                        lum = np.float32(0.2126) * wr + np.float32(0.7152) * wg + np.float32(0.0722) * wb
                        sx += lum * ph_d[k, 0]
                        sy += lum * ph_d[k, 1]
                        sz += lum * ph_d[k, 2]
        e[i, 0], e[i, 1], e[i, 2] = er, eg, eb
        dsum[i, 0], dsum[i, 1], dsum[i, 2] = sx, sy, sz
