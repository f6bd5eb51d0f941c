"""The world's background radiance over directions: a constant colour or an equirectangular image.

An :class:`Environment` is either Blender's plain world colour (a Background shader with an
unlinked Color) or an Environment Texture (equirectangular projection) times the Background's
Strength, seen through a rotation (the Mapping node between Texture Coordinate and the texture).

Cycles' equirectangular convention (``direction_to_equirectangular``, ``kernel/camera/projection.h``:
the range (-2 pi, pi, -pi, pi)): for the unit direction ``b = rotation @ d`` the texture is looked up at

    u = (atan2(b_y, b_x) - pi) / (-2 pi) = 1/2 - atan2(b_y, b_x) / (2 pi)
    v = (acos(b_z) - pi) / (-pi)         = 1 - acos(b_z) / pi

so +X is the image's centre column, +Y a quarter to its left, the zenith its top row and the nadir
its bottom one (``tests/blender/test_environment_cycles.py`` checks it against a Cycles render). The
lookup is ``textures.images.lookup`` with the node's interpolation and REPEAT extension, as Cycles'
environment images.

Importance sampling (next-event estimation of an image world): the map's luminance, averaged over
the cells of a grid of at most 2048 x 1024 (the image's own pixels when it is no larger; block means
of the full-resolution pixels otherwise, so a 16K map costs a 2K table while radiance lookups stay at
full resolution) and widened by the reconstruction filter's reach (the mean of a bilinear surface over
a pixel is [1/8, 3/4, 1/8] of it and its neighbours along each axis), weighted by each cell's solid
angle, is a piecewise-constant 2D distribution: a marginal over rows, a conditional over the columns of each row
(pbrt-v4's ``PiecewiseConstant2D``, Cycles' world importance map). A sample is uniform in solid angle
inside its cell (uniform in z = cos theta and in phi), so the pdf in solid angle is the cell's
luminance over the sum of luminance x solid angle: exactly constant per cell, no 1 / sin theta at the
poles. A constant world is sampled uniformly over the sphere.

Which worlds are sampled as lights follows Cycles: a world whose colour does not vary with the
direction is not (Cycles disables the background light, "Background MIS has been disabled", when the
world shader has no spatially varying node): BSDF sampling alone serves it well, and its light stays
in the gather (the ILV records), as before. :attr:`Environment.importance_sampled` says which.
"""
from __future__ import annotations

import hashlib
import threading

import numpy as np

from . import jit
from .textures.images import INTERPOLATIONS, lookup

MAX_CELLS = (1024, 2048)  # rows x columns of the sampling table
INV_4PI = 1.0 / (4.0 * np.pi)
_LUM = np.array([0.2126, 0.7152, 0.0722], np.float64)  # Rec. 709, as sampling.luminance


class Environment:
    """The radiance arriving from infinitely far away along each direction (module docstring).

    Build one with :meth:`constant`, :meth:`equirect` or :meth:`from_scene`; it is immutable, its
    sampling table built once on first use.
    """

    def __init__(self, color=(0.0, 0.0, 0.0), image=None, strength=1.0, rotation=None, interpolation="Linear"):
        self.image = image
        self.color = _finite_rgb(color, "world colour")          # the constant world's radiance
        self.strength = _finite_rgb(strength, "Background strength")  # RGB scale of an image world
        self.rotation = _rotation(rotation)
        if interpolation not in INTERPOLATIONS:
            raise ValueError(f"environment interpolation {interpolation!r}: choose from {', '.join(INTERPOLATIONS)}")
        self.interpolation = interpolation
        self._table = None
        self._lock = threading.Lock()
        self._digest = None

    def __getstate__(self):  # picklable and copyable: the lock is per object
        state = dict(self.__dict__)
        del state["_lock"]
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._lock = threading.Lock()

    # -- construction -----------------------------------------------------------------------
    @staticmethod
    def constant(color):
        """A world of one colour (radiance, linear RGB) in every direction."""
        return Environment(color=color)

    @staticmethod
    def equirect(image, strength, rotation=np.eye(3), interpolation="Linear"):
        """An Environment Texture of ``image`` (a ``textures.images.ImageTexture``) times ``strength``
        (the Background's Strength, a number or an RGB scale).

        ``rotation`` (3, 3) maps world directions to the texture's: the texture is looked up at
        ``rotation @ d`` (the Mapping node's rotation as Cycles applies it to the vector). A matrix
        with scale is replaced by its nearest orthogonal matrix; a non-finite or singular one raises
        ``ValueError`` (the exporter then falls back to the world colour)."""
        if image is None:
            raise ValueError("an image world needs an image")
        return Environment(image=image, strength=strength, rotation=rotation, interpolation=interpolation)

    @staticmethod
    def from_scene(scene):
        """``scene.environment`` when it is an :class:`Environment`, else the constant ``scene.world``."""
        env = getattr(scene, "environment", None)
        if isinstance(env, Environment):
            return env
        return Environment.constant(scene.world)

    # -- properties -----------------------------------------------------------------------------
    @property
    def is_textured(self):
        return self.image is not None

    @property
    def is_black(self):
        """No light at all (a black colour, a zero strength or an all-black image)."""
        if self.image is None:
            return not self.color.max() > 0
        return not (self.strength.max() > 0 and np.asarray(self.image.mean[:3]).max() > 0)

    @property
    def importance_sampled(self):
        """Whether next-event estimation samples this world as a light (an image world that is not black)."""
        return self.is_textured and not self.is_black

    @property
    def digest(self):
        """A stable hex digest of what the radiance depends on (the image by its own digest)."""
        if self._digest is None:
            h = hashlib.blake2b(digest_size=16)
            if self.image is None:
                h.update(b"constant")
                h.update(self.color.tobytes())
            else:
                h.update(f"equirect:{self.interpolation}:{self.image.digest}".encode())
                h.update(self.strength.tobytes())
                h.update(self.rotation.tobytes())
            self._digest = h.hexdigest()
        return self._digest

    def __repr__(self):
        if self.image is None:
            return f"Environment.constant({self.color.tolist()})"
        return f"Environment.equirect({self.image!r}, strength={self.strength.tolist()})"

    # -- radiance ---------------------------------------------------------------------------------
    def radiance(self, d):
        """(n, 3) float32 radiance arriving along the world directions ``d`` (n, 3) (need not be unit)."""
        d = np.asarray(d)
        n = len(d)
        if self.image is None:
            return np.tile(self.color, (n, 1))
        uv = np.empty((n, 2), np.float32)
        _equirect_uv_kernel(np.ascontiguousarray(d, np.float32), self.rotation, uv)
        return self.radiance_at(uv)

    def radiance_at(self, uv):
        """(n, 3) float32 radiance of an image world at its texture coordinates ``uv`` (n, 2)
        float32 (:func:`equirect_uv` of the directions): the lookup, times the strength, with
        negative and non-finite values as 0."""
        rgb = lookup(self.image, uv, self.interpolation, "REPEAT")[:, :3] * self.strength
        return np.maximum(np.nan_to_num(rgb, nan=0.0, posinf=0.0), 0.0).astype(np.float32)

    # -- importance sampling -----------------------------------------------------------------------
    def sample(self, u1, u2):
        """Directions for uniform numbers (u1, u2) in [0, 1): (wi (n, 3) float32, pdf (n,) float32 in
        solid angle). u1 picks the row (then z inside it), u2 the column (then phi), so stratified
        numbers stay stratified over the map."""
        u1 = np.asarray(u1, np.float64)
        u2 = np.asarray(u2, np.float64)
        t = self._sampling_table()
        if t is None:  # constant (or black) world: uniform over the sphere
            z = 1.0 - 2.0 * u1
            phi = 2.0 * np.pi * u2
            r = np.sqrt(np.clip(1.0 - z * z, 0.0, 1.0))
            wi = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
            return wi.astype(np.float32), np.full(len(z), INV_4PI, np.float32)
        n = len(u1)
        wi = np.empty((n, 3), np.float32)
        pdf = np.empty(n, np.float32)
        _sample_kernel(*self.sampling_arrays(), u1, u2, wi, pdf)
        return wi, pdf

    def pdf(self, wi):
        """(n,) float32 solid-angle density of :meth:`sample` at the unit directions ``wi``."""
        wi = np.asarray(wi)
        t = self._sampling_table()
        if t is None:
            return np.full(len(wi), INV_4PI, np.float32)
        out = np.empty(len(wi), np.float32)
        _pdf_kernel(t["pdf"], self.rotation, np.ascontiguousarray(wi, np.float32), out)
        return out

    def sampling_arrays(self):
        """The sampling table of an image world as the compiled samplers take it: (marginal,
        conditional, pdf, z_edges, rotation), the arguments of :func:`sample_direction` before its
        numbers (:func:`direction_pdf` takes pdf and rotation, :func:`equirect_uv` the rotation)."""
        t = self._sampling_table()
        if t is None:
            raise ValueError("a constant world has no sampling table (it is sampled uniformly)")
        return t["marginal"], t["conditional"], t["pdf"], t["z_edges"], self.rotation

    def _sampling_table(self):
        """The piecewise-constant distribution (built once), or None for a constant world."""
        if self.image is None:
            return None
        if self._table is None:
            with self._lock:
                if self._table is None:
                    self._table = _build_table(self)
        return self._table


# -- the sampling table ---------------------------------------------------------------------------

def cell_luminance(image, interpolation="Linear", max_cells=MAX_CELLS):
    """(rows, cols) float64: the image's mean luminance over the cells of a grid of at most
    ``max_cells`` (row 0 = the bottom), widened by the reconstruction filter (not for Closest).

    One compiled pass over the full-resolution pixels (8-bit ones decoded through the image's
    table), no copy of the image."""
    h, w = image.height, image.width
    rows, cols = min(h, max_cells[0]), min(w, max_cells[1])
    r_edges = (np.arange(rows + 1) * h) // rows
    c_edges = (np.arange(cols + 1) * w) // cols
    sums = np.zeros((rows, cols), np.float64)
    decode = image.lut is not None
    _cell_sums_kernel(image.data, image.lut if decode else np.zeros((4, 256), np.float32), decode,
                      r_edges, c_edges, sums)
    out = sums / (np.diff(r_edges)[:, None] * np.diff(c_edges)[None, :])
    if interpolation != "Closest":
        # the bilinear (or wider) surface reaches half a pixel into the neighbouring cells: of a cell
        # f pixels wide, 1 / (8 f) of the mean comes from each neighbour (exact for f = 1)
        for axis, f in ((0, h / rows), (1, w / cols)):
            side = 1.0 / (8.0 * f)
            out = side * (np.roll(out, 1, axis=axis) + np.roll(out, -1, axis=axis)) + (1.0 - 2.0 * side) * out
    return out


@jit.kernel
def _cell_sums_kernel(data, lut, decode, r_edges, c_edges, sums):
    """sums[j, i] = the sum of the pixels' luminance (Rec. 709; negative and non-finite -> 0) over
    cell (j, i): pixel rows r_edges[j] .. r_edges[j + 1], columns c_edges[i] .. c_edges[i + 1]."""
    lr, lg, lb = np.float32(0.2126), np.float32(0.7152), np.float32(0.0722)
    for j in range(sums.shape[0]):
        for y in range(r_edges[j], r_edges[j + 1]):
            for i in range(sums.shape[1]):
                acc = 0.0
                for x in range(c_edges[i], c_edges[i + 1]):
                    if decode:  # (the cast only types the branch for float data, which never takes it)
                        v = (lut[0, np.int64(data[y, x, 0])] * lr + lut[1, np.int64(data[y, x, 1])] * lg
                             + lut[2, np.int64(data[y, x, 2])] * lb)
                    else:
                        v = (np.float32(data[y, x, 0]) * lr + np.float32(data[y, x, 1]) * lg
                             + np.float32(data[y, x, 2]) * lb)
                    if v > 0 and v < np.inf:
                        acc += v
                sums[j, i] += acc


def _build_table(env):
    lum = cell_luminance(env.image, env.interpolation) * float(_LUM @ env.strength.astype(np.float64))
    lum = np.maximum(np.nan_to_num(lum, nan=0.0, posinf=0.0), 0.0)
    rows, cols = lum.shape
    z_edges = -np.cos(np.pi * np.arange(rows + 1) / rows)  # v = j / rows: theta = pi (1 - v)
    z_edges[0], z_edges[-1] = -1.0, 1.0
    cell_omega = (z_edges[1:] - z_edges[:-1]) * (2.0 * np.pi / cols)  # solid angle of a cell of each row
    row_weight = lum.sum(axis=1) * cell_omega
    total = row_weight.sum()
    if not total > 0:  # nothing to sample (is_black): uniform, so pdf and sample stay consistent
        lum = np.ones_like(lum)
        row_weight = lum.sum(axis=1) * cell_omega
        total = row_weight.sum()
    marginal = np.concatenate([[0.0], np.cumsum(row_weight)]) / total
    marginal[-1] = 1.0
    row_sum = lum.sum(axis=1, keepdims=True)
    cond = np.concatenate([np.zeros((rows, 1)), np.cumsum(lum, axis=1)], axis=1)
    cond = np.where(row_sum > 0, cond / np.where(row_sum > 0, row_sum, 1.0), np.linspace(0.0, 1.0, cols + 1)[None])
    cond[:, -1] = 1.0
    return {"pdf": lum / total, "marginal": marginal, "conditional": np.ascontiguousarray(cond), "z_edges": z_edges}


# -- the per-direction passes (``jit``) -------------------------------------------------------------

@jit.helper
def _texture_direction(rot, x, y, z):
    """rot @ (x, y, z), normalized (float64); (0, 0, 0) stays zero."""
    bx = rot[0, 0] * x + rot[0, 1] * y + rot[0, 2] * z
    by = rot[1, 0] * x + rot[1, 1] * y + rot[1, 2] * z
    bz = rot[2, 0] * x + rot[2, 1] * y + rot[2, 2] * z
    length = np.sqrt(bx * bx + by * by + bz * bz)
    if length > 0:
        bx, by, bz = bx / length, by / length, bz / length
    return bx, by, bz


@jit.helper
def _upper_bound(cdf, lo, hi, x):
    """The last index i in [lo, hi) with cdf[i] <= x (cdf ascending, cdf[lo] <= x)."""
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if cdf[mid] <= x:
            lo = mid
        else:
            hi = mid
    return lo


@jit.helper
def sample_direction(marginal, cond, pdf_table, z_edges, rot, u1, u2):
    """One sample of the table for numbers (u1, u2) (float64): u1 picks a row by the marginal CDF
    (its remainder z inside the row), u2 a column by the row's conditional CDF (its remainder
    phi); the direction is uniform in solid angle inside the cell, turned back by rot^T.
    Returns (wx, wy, wz, pdf, u, v): the direction, its pdf and its texture coordinates."""
    rows, cols = pdf_table.shape
    a = min(max(u1, 0.0), 1.0)
    j = min(_upper_bound(marginal, 0, rows + 1, a), rows - 1)
    span = marginal[j + 1] - marginal[j]
    t = min(max((a - marginal[j]) / span, 0.0), 1.0) if span > 0 else 0.5
    z = z_edges[j] + t * (z_edges[j + 1] - z_edges[j])
    b = min(max(u2, 0.0), 1.0)
    i = min(_upper_bound(cond[j], 0, cols + 1, b), cols - 1)
    span = cond[j, i + 1] - cond[j, i]
    s = min(max((b - cond[j, i]) / span, 0.0), 1.0) if span > 0 else 0.5
    u = (i + s) / cols
    phi = np.pi - 2.0 * np.pi * u
    r = np.sqrt(min(max(1.0 - z * z, 0.0), 1.0))
    bx, by, bz = r * np.cos(phi), r * np.sin(phi), z
    # rot^T b
    return (rot[0, 0] * bx + rot[1, 0] * by + rot[2, 0] * bz, rot[0, 1] * bx + rot[1, 1] * by + rot[2, 1] * bz,
            rot[0, 2] * bx + rot[1, 2] * by + rot[2, 2] * bz, pdf_table[j, i], u,
            (np.arccos(min(max(z, -1.0), 1.0)) - np.pi) / (-np.pi))


@jit.helper
def equirect_uv(rot, x, y, z):
    """Cycles' ``direction_to_equirectangular`` of rot @ (x, y, z) (module docstring): (u, v) float64."""
    bx, by, bz = _texture_direction(rot, x, y, z)
    return (np.arctan2(by, bx) - np.pi) / (-2.0 * np.pi), (np.arccos(min(max(bz, -1.0), 1.0)) - np.pi) / (-np.pi)


@jit.helper
def cell_pdf(pdf_table, u, v):
    """The table's value in the cell of texture coordinates (u, v)."""
    rows, cols = pdf_table.shape
    i = min(max(np.int64(u * cols), 0), cols - 1)
    j = min(max(np.int64(v * rows), 0), rows - 1)
    return pdf_table[j, i]


@jit.helper
def direction_pdf(pdf_table, rot, x, y, z):
    """The table's value in the cell of the direction (x, y, z) (float64; 0 for a zero direction)."""
    if not (x * x + y * y + z * z > 0):
        return 0.0
    u, v = equirect_uv(rot, x, y, z)
    return cell_pdf(pdf_table, u, v)


@jit.kernel
def _equirect_uv_kernel(d, rot, uv):
    """:func:`equirect_uv` per row."""
    for k in range(d.shape[0]):
        uv[k, 0], uv[k, 1] = equirect_uv(rot, np.float64(d[k, 0]), np.float64(d[k, 1]), np.float64(d[k, 2]))


@jit.kernel
def _sample_kernel(marginal, cond, pdf_table, z_edges, rot, u1, u2, wi, pdf):
    """``Environment.sample``: :func:`sample_direction` per pair of numbers."""
    for k in range(u1.shape[0]):
        wx, wy, wz, p, _, _ = sample_direction(marginal, cond, pdf_table, z_edges, rot, u1[k], u2[k])
        wi[k, 0], wi[k, 1], wi[k, 2] = wx, wy, wz
        pdf[k] = p


@jit.kernel
def _pdf_kernel(pdf_table, rot, wi, out):
    """``Environment.pdf``: :func:`direction_pdf` per row."""
    for k in range(wi.shape[0]):
        out[k] = direction_pdf(pdf_table, rot, np.float64(wi[k, 0]), np.float64(wi[k, 1]), np.float64(wi[k, 2]))


# -- small helpers -----------------------------------------------------------------------------------

def _finite_rgb(value, what):
    a = np.asarray(value, np.float64).reshape(-1)
    if a.size == 1:
        a = np.repeat(a, 3)
    if a.size < 3 or not np.isfinite(a[:3]).all():
        raise ValueError(f"{what} must be a finite number or RGB, got {value!r}")
    return a[:3].astype(np.float32)


def _rotation(m):
    if m is None:
        return np.eye(3)
    m = np.asarray(m, np.float64)
    if m.shape != (3, 3) or not np.isfinite(m).all():
        raise ValueError(f"the environment's rotation must be a finite 3 x 3 matrix, got shape {m.shape}")
    u, s, vt = np.linalg.svd(m)
    if not s.min() > 1e-9 * max(s.max(), 1e-300):
        raise ValueError("the environment's rotation is singular")
    return u @ vt  # the nearest orthogonal matrix (a mirrored map stays mirrored)

