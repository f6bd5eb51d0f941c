"""The reduced BSDFs: Lambertian diffuse, GGX glossy, smooth mirror and smooth glass.

A material row (``scene.Materials``) becomes, at shading time:

* **delta glass** when ``transmission > 0.5``: a smooth dielectric with exact
  Fresnel; reflection is white, each refraction is tinted by sqrt(base colour), so
  a pass through two interfaces is tinted by the base colour (as Cycles' Principled
  BSDF with Transmission Weight 1). Rough glass is rendered smooth.
* **delta mirror** when ``metallic > 0.5`` and ``roughness < MIRROR_ROUGHNESS``:
  perfect reflection tinted by Schlick's Fresnel with F0 = base colour.
* otherwise a **non-delta mixture**: Lambert with albedo
  ``base * (1 - metallic) * (1 - transmission) * (1 - F0_dielectric)`` plus a GGX
  lobe (alpha = roughness^2, Smith G, Schlick F) with
  ``F0 = lerp(F0_dielectric, base, metallic)`` and ``F0_dielectric =
  ((ior - 1) / (ior + 1))^2 * 2 * specular`` (Principled's Specular IOR Level, 0.5
  neutral, 0 = no specular layer, which makes the surface exactly Lambertian).

Cycles' Principled BSDF adds multiple-scattering energy compensation and an F82
metal tint; those are not modelled (small differences on rough metals and coats).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import jit
from .sampling import cosine_hemisphere, dot, luminance, normalize, to_world

MIRROR_ROUGHNESS = 0.02
MIN_ALPHA = 0.05 ** 2  # glossy lobes narrower than this are widened (NEE cannot sample a near-delta lobe)


@dataclass
class MaterialTable:
    """Per-material shading constants derived once from ``scene.Materials``."""

    kd: np.ndarray           # (K, 3) Lambert albedo
    f0: np.ndarray           # (K, 3) GGX Fresnel at normal incidence
    spec_on: np.ndarray      # (K,) bool, the GGX lobe exists
    alpha: np.ndarray        # (K,) GGX alpha
    glass: np.ndarray        # (K,) bool
    mirror: np.ndarray       # (K,) bool
    ior: np.ndarray          # (K,)
    tint: np.ndarray         # (K, 3) refraction tint (glass) / F0 (mirror)
    emission: np.ndarray     # (K, 3) radiance
    p_spec: np.ndarray       # (K,) probability of sampling the GGX lobe
    opacity: np.ndarray = None  # (K,) float32 in [0, 1]: Principled Alpha (1 opaque; the tracer's alpha test)

    def __post_init__(self):
        self.delta = self.glass | self.mirror
        e = self.emission
        self.emissive = (e[:, 0] > 0) | (e[:, 1] > 0) | (e[:, 2] > 0)  # (a max along rows is slower)
        if self.opacity is None:
            self.opacity = np.ones(len(self.kd), np.float32)

    @staticmethod
    def build(materials):
        """The table of a ``scene.Materials`` (a default grey row for an empty one)."""
        if len(materials) == 0:  # never index an empty table
            from .scene import Materials

            materials = Materials()
            materials.add("Default")
        alpha = materials.alpha if len(materials.alpha) == len(materials) else np.ones(len(materials), np.float32)
        return MaterialTable.from_principled(materials.base_color, materials.roughness, materials.metallic,
                                             materials.specular, materials.transmission, materials.ior,
                                             materials.emission, alpha)

    @staticmethod
    def from_principled(base_color, roughness, metallic, specular, transmission, ior, emission, alpha):
        """The reduction of Principled BSDF inputs to table rows, for n rows at once (module docstring).

        ``base_color`` and ``emission`` (n, 3) (emission = Emission Color x Strength), the rest (n,):
        Roughness, Metallic, Specular IOR Level, Transmission Weight, IOR, Alpha. NaN inputs take
        Blender's defaults; every input is clamped to its socket's range.
        """
        f32 = np.float32
        n = len(roughness)
        cols = [np.ascontiguousarray(np.broadcast_to(np.asarray(x, f32), shape))
                for x, shape in ((base_color, (n, 3)), (roughness, (n,)), (metallic, (n,)), (specular, (n,)),
                                 (transmission, (n,)), (ior, (n,)), (emission, (n, 3)), (alpha, (n,)))]
        kd, f0, tint, le = (np.empty((n, 3), f32) for _ in range(4))
        rough2, ior_out, opacity = (np.empty(n, f32) for _ in range(3))
        glass, mirror = np.empty(n, np.bool_), np.empty(n, np.bool_)
        _principled_kernel(*cols, kd, f0, rough2, glass, mirror, ior_out, tint, le, opacity)
        return MaterialTable.from_lobes(kd, f0, rough2, glass, mirror, ior_out, tint, le, opacity)

    @staticmethod
    def from_lobes(kd, f0, alpha, glass, mirror, ior, tint, emission, opacity):
        """Rows from the lobes themselves (n rows): Lambert albedo ``kd``, GGX ``f0`` and ``alpha``
        (widened to :data:`MIN_ALPHA`), the delta flags with their ``ior`` / ``tint``, ``emission``
        and ``opacity``; the GGX lobe's existence and its sampling probability follow from them."""
        spec_on = (luminance(f0) > 1e-6) & ~glass & ~mirror
        lum_kd, lum_s = luminance(kd), np.where(spec_on, luminance(f0), 0.0)
        p_spec = np.where(lum_kd + lum_s > 0, lum_s / np.maximum(lum_kd + lum_s, 1e-12), 0.0)
        p_spec = np.where(spec_on, np.clip(p_spec, 0.1, 0.9), 0.0)
        p_spec = np.where(spec_on & (lum_kd <= 1e-6), 1.0, p_spec)
        f32 = np.float32
        return MaterialTable(kd.astype(f32), f0.astype(f32), spec_on, np.maximum(alpha, MIN_ALPHA).astype(f32),
                             glass, mirror, ior.astype(f32), tint.astype(f32), emission.astype(f32, copy=False),
                             p_spec.astype(f32), np.asarray(opacity, f32))


def concat_tables(tables):
    """One :class:`MaterialTable` of the rows of ``tables``, in order (per-point rows of several batches)."""
    if len(tables) == 1:
        return tables[0]
    return MaterialTable(*(np.concatenate([getattr(t, f) for t in tables]) for f in MaterialTable.__dataclass_fields__))


@jit.helper
def _socket(x, default, lo, hi):
    """A Principled input as Blender reads it: NaN -> the socket's ``default``, clamped to [lo, hi]."""
    if x != x:
        x = default
    return min(max(np.float64(x), lo), hi)


@jit.kernel
def _principled_kernel(base, rough, metal, spec, trans, ior, emission, alpha, kd, f0, rough2, glass, mirror, ior_out,
                       tint, le, opacity):
    """``MaterialTable.from_principled``'s reduction, row by row (module docstring; in float64)."""
    big = np.float64(np.finfo(np.float32).max)  # an infinite emission stays the largest float32
    for i in range(rough.shape[0]):
        m = _socket(metal[i], 0.0, 0.0, 1.0)
        t = _socket(trans[i], 0.0, 0.0, 1.0)
        r = _socket(rough[i], 0.5, 0.0, 1.0)
        eta = _socket(ior[i], 1.5, 1.0001, 10.0)
        s = _socket(spec[i], 0.5, 0.0, 1.0)
        f0_d = min(max(((eta - 1.0) / (eta + 1.0)) ** 2 * 2.0 * s, 0.0), 1.0)
        is_glass = t > 0.5
        is_mirror = not is_glass and m > 0.5 and r < MIRROR_ROUGHNESS
        for c in range(3):
            b = _socket(base[i, c], 0.8, 0.0, 1.0)
            kd[i, c] = b * (1.0 - m) * (1.0 - t) * (1.0 - f0_d)
            f0[i, c] = 0.0 if is_glass else f0_d * (1.0 - m) + b * m
            tint[i, c] = np.sqrt(b) if is_glass else (b if is_mirror else 0.0)
            le[i, c] = _socket(emission[i, c], 0.0, 0.0, big)
        rough2[i] = r * r
        glass[i], mirror[i] = is_glass, is_mirror
        ior_out[i] = eta
        opacity[i] = _socket(alpha[i], 1.0, 0.0, 1.0)


# -- GGX pieces ---------------------------------------------------------------------
def _ggx_d(cos_h, a2):
    d = cos_h * cos_h * (a2 - 1.0) + 1.0
    return a2 / (np.pi * d * d)


def _smith_g1(cos_v, a2):
    c = np.abs(cos_v)
    return 2.0 * c / (c + np.sqrt(a2 + (1.0 - a2) * c * c))


def _schlick(f0, cos_d):
    m = np.clip(1.0 - cos_d, 0.0, 1.0)
    return f0 + (1.0 - f0) * (m ** 5)[:, None]


def evaluate(mt: MaterialTable, mat, n, wo, wi):
    """BSDF x cos(theta_i) for non-delta materials; (n, 3).

    ``n`` is the shading normal turned to the side of ``wo``.
    """
    cos_i = dot(n, wi)
    cos_o = dot(n, wo)
    above = (cos_i > 0) & (cos_o > 0)
    out = np.take(mt.kd, mat, axis=0) * (np.where(above, cos_i, 0) * np.float32(1 / np.pi))[:, None]
    spec = mt.spec_on[mat] & above
    if spec.any():
        idx = np.nonzero(spec)[0]
        out[idx] += _ggx_value(mt, mat[idx], n[idx], wo[idx], wi[idx], cos_i[idx], cos_o[idx])
    return out


def _ggx_value(mt, mat, n, wo, wi, cos_i, cos_o):
    a2 = mt.alpha[mat] ** 2
    h = normalize(wo + wi)
    cos_h = np.clip(dot(n, h), 0, 1)
    d = _ggx_d(cos_h, a2)
    g = _smith_g1(cos_o, a2) * _smith_g1(cos_i, a2)
    f = _schlick(mt.f0[mat], np.clip(dot(wi, h), 0, 1))
    return f * (d * g / (4.0 * np.maximum(cos_o, 1e-7)))[:, None]


def pdf(mt, mat, n, wo, wi):
    """Solid-angle pdf of :func:`sample` for the direction ``wi``."""
    cos_i = dot(n, wi)
    p_s = mt.p_spec[mat]
    p = (1.0 - p_s) * np.maximum(cos_i, 0) / np.pi
    spec = mt.spec_on[mat]
    if spec.any():
        idx = np.nonzero(spec)[0]
        a2 = mt.alpha[mat[idx]] ** 2
        h = normalize(wo[idx] + wi[idx])
        cos_h = np.clip(dot(n[idx], h), 0, 1)
        p[idx] += p_s[idx] * _ggx_d(cos_h, a2) * cos_h / (4.0 * np.maximum(np.abs(dot(wo[idx], h)), 1e-7))
    return p


def sample(mt: MaterialTable, mat, n, wo, u_lobe, u1, u2):
    """Sample the non-delta mixture. Returns (wi, weight = f cos / pdf, valid).

    (u1, u2) are the stratified numbers of the gather cell: for the diffuse lobe
    they map through :func:`cosine_hemisphere`, for GGX through the half-vector
    distribution, so stratification carries over to both lobes.
    """
    n_pts = len(mat)
    wi = np.empty((n_pts, 3), np.float32)
    use_spec = mt.spec_on[mat] & (u_lobe < mt.p_spec[mat])
    diff = ~use_spec
    if diff.any():
        wi[diff] = to_world(cosine_hemisphere(u1[diff], u2[diff]).astype(np.float32), n[diff])
    if use_spec.any():
        idx = np.nonzero(use_spec)[0]
        a2 = mt.alpha[mat[idx]] ** 2
        cos_h = np.sqrt(np.clip((1.0 - u1[idx]) / (1.0 + (a2 - 1.0) * u1[idx]), 0, 1))
        sin_h = np.sqrt(np.clip(1.0 - cos_h * cos_h, 0, 1))
        phi = 2 * np.pi * u2[idx]
        h = to_world(np.stack([sin_h * np.cos(phi), sin_h * np.sin(phi), cos_h], axis=1).astype(np.float32), n[idx])
        wo_i = wo[idx]
        wi[idx] = 2.0 * dot(wo_i, h)[:, None] * h - wo_i
    f = evaluate(mt, mat, n, wo, wi)
    p = pdf(mt, mat, n, wo, wi)
    valid = (p > 1e-8) & (dot(n, wi) > 0)
    weight = np.where(valid[:, None], f / np.maximum(p, 1e-8)[:, None], 0.0).astype(np.float32)
    return wi, weight, valid


def sample_glossy(mt: MaterialTable, mat, n, wo, u1, u2):
    """Sample the GGX lobe alone. Returns (wi, weight = f_glossy cos / pdf_glossy, valid)."""
    a2 = mt.alpha[mat] ** 2
    cos_h = np.sqrt(np.clip((1.0 - u1) / (1.0 + (a2 - 1.0) * u1), 0, 1))
    sin_h = np.sqrt(np.clip(1.0 - cos_h * cos_h, 0, 1))
    phi = 2 * np.pi * u2
    h = to_world(np.stack([sin_h * np.cos(phi), sin_h * np.sin(phi), cos_h], axis=1).astype(np.float32), n)
    wo_h = dot(wo, h)
    wi = (2.0 * wo_h[:, None] * h - wo).astype(np.float32)
    cos_i, cos_o = dot(n, wi), dot(n, wo)
    valid = (cos_i > 0) & (cos_o > 0) & (wo_h > 0)
    value = glossy_value(mt, mat, n, wo, wi)
    pdf_h = _ggx_d(cos_h, a2) * cos_h / (4.0 * np.maximum(np.abs(wo_h), 1e-7))
    weight = np.where(valid[:, None], value / np.maximum(pdf_h, 1e-12)[:, None], 0.0).astype(np.float32)
    return wi, weight, valid


def glossy_value(mt: MaterialTable, mat, n, wo, wi):
    """The GGX lobe's f x cos(theta_i) alone (0 where the material has none); (n, 3)."""
    cos_i, cos_o = dot(n, wi), dot(n, wo)
    ok = mt.spec_on[mat] & (cos_i > 0) & (cos_o > 0)
    out = np.zeros((len(mat), 3), np.float32)
    if ok.any():
        i = np.nonzero(ok)[0]
        out[i] = _ggx_value(mt, mat[i], n[i], wo[i], wi[i], cos_i[i], cos_o[i])
    return out


# -- delta events (a compiled form only: the camera chain and path continuation share it) ----------
@jit.helper
def fresnel_dielectric(cos_i, eta):
    """Exact unpolarized Fresnel reflectance; ``eta`` = n_transmitted / n_incident. Returns
    (F, cos_t) for scalars, in float64; F = 1 under total internal reflection."""
    sin2_t = (1.0 - cos_i * cos_i) / (eta * eta)
    if sin2_t >= 1.0:
        return 1.0, 0.0
    cos_t = np.sqrt(min(max(1.0 - sin2_t, 0.0), 1.0))
    rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    return 0.5 * (rs * rs + rp * rp), cos_t


@jit.helper
def delta_scatter_helper(glass, mirror, ior, tint, m, gx, gy, gz, sx, sy, sz, dx, dy, dz, u):
    """One ray (dx, dy, dz) scattered by the delta material ``m`` at a point with the stored
    (unflipped) normals g, s. Returns (wx, wy, wz, tr, tg, tb, refracted): see :func:`delta_scatter`."""
    one = np.float32(1.0)
    zero = np.float32(0.0)
    entering = gx * dx + gy * dy + gz * dz < 0
    if not entering:  # the normal faces the incoming ray
        sx, sy, sz = -sx, -sy, -sz
    cos_i = min(max(-(sx * dx + sy * dy + sz * dz), zero), one)
    tr, tg, tb = one, one, one
    refract = False
    eta, cos_t = one, zero
    if glass[m]:
        eta = ior[m] if entering else one / ior[m]
        fr, ct = fresnel_dielectric(cos_i, eta)
        refract = u >= fr
        cos_t = np.float32(ct)
    if refract:  # d / eta + (cos_i / eta - cos_t) n
        c = cos_i / eta - cos_t
        wx, wy, wz = dx / eta + c * sx, dy / eta + c * sy, dz / eta + c * sz
        tr, tg, tb = tint[m, 0], tint[m, 1], tint[m, 2]
    else:  # the mirror direction d + 2 cos_i n
        c = np.float32(2.0) * cos_i
        wx, wy, wz = dx + c * sx, dy + c * sy, dz + c * sz
        if mirror[m]:  # Schlick's Fresnel with F0 = the tint
            x = min(max(one - cos_i, zero), one)
            f5 = x * x * x * x * x
            tr = tint[m, 0] + (one - tint[m, 0]) * f5
            tg = tint[m, 1] + (one - tint[m, 1]) * f5
            tb = tint[m, 2] + (one - tint[m, 2]) * f5
    wn = max(np.sqrt(wx * wx + wy * wy + wz * wz), np.float32(1e-30))
    return wx / wn, wy / wn, wz / wn, tr, tg, tb, refract


@jit.kernel
def _delta_scatter_kernel(glass, mirror, ior, tint, mat, ng_raw, ns_raw, d, u, new_dir, out_tint, refracted):
    for i in range(mat.shape[0]):
        wx, wy, wz, tr, tg, tb, refr = delta_scatter_helper(glass, mirror, ior, tint, mat[i], ng_raw[i, 0],
                                                            ng_raw[i, 1], ng_raw[i, 2], ns_raw[i, 0], ns_raw[i, 1],
                                                            ns_raw[i, 2], d[i, 0], d[i, 1], d[i, 2], u[i])
        new_dir[i, 0], new_dir[i, 1], new_dir[i, 2] = wx, wy, wz
        out_tint[i, 0], out_tint[i, 1], out_tint[i, 2] = tr, tg, tb
        refracted[i] = refr


def delta_scatter(mt: MaterialTable, mat, ng_raw, ns_raw, d, u):
    """Scatter rays ``d`` at delta materials. Returns (new_dir, tint, refracted).

    ``ng_raw``/``ns_raw`` are the stored (unflipped) normals: their side against
    ``d`` says whether the ray enters or leaves glass. One branch is chosen with
    probability equal to its Fresnel weight, so the tint carries no Fresnel factor
    (glass: 1 on reflection, sqrt(base) on refraction; a mirror: Schlick with F0 = base).
    """
    n = len(mat)
    new_dir = np.empty((n, 3), np.float32)
    tint = np.empty((n, 3), np.float32)
    refracted = np.empty(n, np.bool_)
    f32 = np.float32
    _delta_scatter_kernel(mt.glass, mt.mirror, mt.ior, mt.tint, np.asarray(mat), np.asarray(ng_raw, f32),
                          np.asarray(ns_raw, f32), np.asarray(d, f32), np.asarray(u), new_dir, tint, refracted)
    return new_dir, tint, refracted


@jit.kernel
def _delta_split_kernel(glass, mirror, ior, tint, mat, ng_raw, ns_raw, d, refl_dir, refl_tint, refr_dir, refr_tint,
                        fresnel):
    for i in range(mat.shape[0]):
        m = mat[i]
        gx, gy, gz = ng_raw[i, 0], ng_raw[i, 1], ng_raw[i, 2]
        sx, sy, sz = ns_raw[i, 0], ns_raw[i, 1], ns_raw[i, 2]
        dx, dy, dz = d[i, 0], d[i, 1], d[i, 2]
        fr = 1.0
        if glass[m]:
            entering = gx * dx + gy * dy + gz * dz < 0
            c = -(sx * dx + sy * dy + sz * dz) if entering else sx * dx + sy * dy + sz * dz
            eta = ior[m] if entering else 1.0 / ior[m]
            fr = fresnel_dielectric(min(max(c, 0.0), 1.0), eta)[0]
        wx, wy, wz, tr, tg, tb, _ = delta_scatter_helper(glass, mirror, ior, tint, m, gx, gy, gz, sx, sy, sz,
                                                         dx, dy, dz, np.float32(-1.0))  # u < F: the mirror branch
        refl_dir[i, 0], refl_dir[i, 1], refl_dir[i, 2] = wx, wy, wz
        refl_tint[i, 0], refl_tint[i, 1], refl_tint[i, 2] = tr, tg, tb
        wx, wy, wz, tr, tg, tb, refracted = delta_scatter_helper(glass, mirror, ior, tint, m, gx, gy, gz, sx, sy,
                                                                 sz, dx, dy, dz, np.float32(0.999999))  # u >= F < 1
        if not refracted:  # a mirror, or total internal reflection: one branch, weight 1
            fr = 1.0
        refr_dir[i, 0], refr_dir[i, 1], refr_dir[i, 2] = wx, wy, wz
        refr_tint[i, 0], refr_tint[i, 1], refr_tint[i, 2] = tr, tg, tb
        fresnel[i] = fr


def ior_ratio(mt: MaterialTable, mat, ng_raw, d):
    """(n,) float32: the IOR ratio eta = n_transmitted / n_incident that rays ``d`` cross at
    materials ``mat`` (stored normals ``ng_raw``): the IOR entering, its inverse leaving, as
    ``delta_scatter`` refracts."""
    ior = np.asarray(mt.ior[mat], np.float32)
    entering = np.einsum("ij,ij->i", np.asarray(ng_raw, np.float32), np.asarray(d, np.float32)) < 0
    return np.where(entering, ior, np.float32(1.0) / np.maximum(ior, np.float32(1e-6)))


def delta_split(mt: MaterialTable, mat, ng_raw, ns_raw, d):
    """Both branches of rays ``d`` at delta materials, for splitting instead of choosing: (reflected
    direction, its tint, refracted direction, its tint, F). The reflection weighs F and the refraction
    1 - F (each tint as :func:`delta_scatter` gives it, without the Fresnel factor); a mirror, or glass
    under total internal reflection, has F = 1 (no refraction)."""
    n = len(mat)
    f32 = np.float32
    out = [np.empty((n, 3), f32) for _ in range(4)]
    fresnel = np.empty(n, np.float64)
    _delta_split_kernel(mt.glass, mt.mirror, mt.ior, mt.tint, np.asarray(mat), np.asarray(ng_raw, f32),
                        np.asarray(ns_raw, f32), np.asarray(d, f32), *out, fresnel)
    return out[0], out[1], out[2], out[3], fresnel.astype(f32)

# -- the compiled form of ``evaluate`` for one direction (``jit``; next-event estimation's kernel) --

@jit.helper
def evaluate_kernel(kd, f0, spec_on, alpha, m, nx, ny, nz, ox, oy, oz, ix, iy, iz):
    """BSDF x cos(theta_i) of material ``m`` (``evaluate``'s rules). Returns (r, g, b)."""
    cos_i = nx * ix + ny * iy + nz * iz
    cos_o = nx * ox + ny * oy + nz * oz
    if not (cos_i > 0 and cos_o > 0):
        return np.float32(0.0), np.float32(0.0), np.float32(0.0)
    lam = cos_i * np.float32(1 / np.pi)
    r, g, b = kd[m, 0] * lam, kd[m, 1] * lam, kd[m, 2] * lam
    if spec_on[m]:
        a2 = np.float64(alpha[m]) ** 2
        hx, hy, hz = ox + ix, oy + iy, oz + iz
        hn = max(np.sqrt(hx * hx + hy * hy + hz * hz), np.float32(1e-30))
        hx, hy, hz = hx / hn, hy / hn, hz / hn
        cos_h = min(max(nx * hx + ny * hy + nz * hz, 0.0), 1.0)
        dd = cos_h * cos_h * (a2 - 1.0) + 1.0
        dist = a2 / (np.pi * dd * dd)
        co, ci = abs(cos_o), abs(cos_i)
        gg = (2.0 * co / (co + np.sqrt(a2 + (1.0 - a2) * co * co))) * (2.0 * ci / (ci + np.sqrt(a2 + (1.0 - a2) * ci * ci)))
        fm = min(max(1.0 - min(max(ix * hx + iy * hy + iz * hz, 0.0), 1.0), 0.0), 1.0) ** 5
        s = dist * gg / (4.0 * max(cos_o, 1e-7))
        r += np.float32((f0[m, 0] + (1.0 - f0[m, 0]) * fm) * s)
        g += np.float32((f0[m, 1] + (1.0 - f0[m, 1]) * fm) * s)
        b += np.float32((f0[m, 2] + (1.0 - f0[m, 2]) * fm) * s)
    return r, g, b


@jit.helper
def sample_kernel(kd, f0, spec_on, alpha, p_spec, m, nx, ny, nz, ox, oy, oz, u_lobe, u1, u2):
    """``sample`` for one point: (wi, weight = f cos / pdf, valid) as
    (ix, iy, iz, wr, wg, wb, valid); ``n`` the shading normal turned to ``wo``'s side."""
    ix, iy, iz, fr, fg, fb, pdf = sample_value_kernel(kd, f0, spec_on, alpha, p_spec, m, nx, ny, nz, ox, oy, oz,
                                                      u_lobe, u1, u2)
    valid = pdf > 1e-8 and nx * ix + ny * iy + nz * iz > 0
    if not valid:
        return ix, iy, iz, np.float32(0.0), np.float32(0.0), np.float32(0.0), False
    inv = 1.0 / max(pdf, 1e-8)
    return ix, iy, iz, np.float32(fr * inv), np.float32(fg * inv), np.float32(fb * inv), True


@jit.helper
def sample_value_kernel(kd, f0, spec_on, alpha, p_spec, m, nx, ny, nz, ox, oy, oz, u_lobe, u1, u2):
    """The direction :func:`sample_kernel` draws, with f cos there and its pdf (``pdf_kernel``):
    (ix, iy, iz, fr, fg, fb, pdf), for callers that weigh the sample themselves (MIS)."""
    # the tangent frame of ``orthonormal_basis`` (Duff et al. 2017)
    sign = np.float32(1.0) if nz >= 0 else np.float32(-1.0)
    a = np.float32(-1.0) / (sign + nz)
    b = nx * ny * a
    tx, ty, tz = np.float32(1.0) + sign * nx * nx * a, sign * b, -sign * nx
    bx, by, bz = b, sign + ny * ny * a, -ny
    a2 = np.float64(alpha[m]) ** 2
    if spec_on[m] and u_lobe < p_spec[m]:  # the GGX lobe: a half vector, wi its mirror of wo
        cos_h = np.sqrt(min(max((1.0 - u1) / (1.0 + (a2 - 1.0) * u1), 0.0), 1.0))
        sin_h = np.sqrt(min(max(1.0 - cos_h * cos_h, 0.0), 1.0))
        phi = 2.0 * np.pi * u2
        lx, ly, lz = np.float32(sin_h * np.cos(phi)), np.float32(sin_h * np.sin(phi)), np.float32(cos_h)
        hx, hy, hz = lx * tx + ly * bx + lz * nx, lx * ty + ly * by + lz * ny, lx * tz + ly * bz + lz * nz
        oh = ox * hx + oy * hy + oz * hz
        ix, iy, iz = np.float32(2.0) * oh * hx - ox, np.float32(2.0) * oh * hy - oy, np.float32(2.0) * oh * hz - oz
    else:  # the diffuse lobe: cosine-weighted (``cosine_hemisphere``)
        cos_t = np.sqrt(min(max(1.0 - u1, 0.0), 1.0))
        sin_t = np.sqrt(min(max(u1, 0.0), 1.0))
        phi = 2.0 * np.pi * u2
        lx, ly, lz = np.float32(sin_t * np.cos(phi)), np.float32(sin_t * np.sin(phi)), np.float32(cos_t)
        ix, iy, iz = lx * tx + ly * bx + lz * nx, lx * ty + ly * by + lz * ny, lx * tz + ly * bz + lz * nz
    fr, fg, fb = evaluate_kernel(kd, f0, spec_on, alpha, m, nx, ny, nz, ox, oy, oz, ix, iy, iz)
    return ix, iy, iz, fr, fg, fb, pdf_kernel(spec_on, alpha, p_spec, m, nx, ny, nz, ox, oy, oz, ix, iy, iz)


@jit.helper
def pdf_kernel(spec_on, alpha, p_spec, m, nx, ny, nz, ox, oy, oz, ix, iy, iz):
    """``pdf`` for one direction (float64): the solid-angle density of :func:`sample_kernel`'s
    mixture of the cosine-weighted diffuse lobe and the GGX half-vector lobe at ``wi``."""
    cos_i = nx * ix + ny * iy + nz * iz
    ps = np.float64(p_spec[m])
    pdf = (1.0 - ps) * max(cos_i, 0.0) / np.pi
    if spec_on[m]:
        a2 = np.float64(alpha[m]) ** 2
        hx, hy, hz = ox + ix, oy + iy, oz + iz
        hn = max(np.sqrt(hx * hx + hy * hy + hz * hz), np.float32(1e-30))
        hx, hy, hz = hx / hn, hy / hn, hz / hn
        cos_h = min(max(nx * hx + ny * hy + nz * hz, 0.0), 1.0)
        dd = cos_h * cos_h * (a2 - 1.0) + 1.0
        pdf += ps * (a2 / (np.pi * dd * dd)) * cos_h / (4.0 * max(abs(ox * hx + oy * hy + oz * hz), 1e-7))
    return pdf
