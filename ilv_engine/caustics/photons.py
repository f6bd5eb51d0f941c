"""Photon shooting for the caustic cache: light that reaches a non-delta surface through mirrors and
glass only (the L S+ D paths of Heckbert's notation; Jensen's caustic photon map).

Photons leave the lights aimed at the scene's delta objects (a projection cone per emission point
towards the bounding sphere of the delta triangles, Jensen's projection map in its simplest form),
follow their delta chains (``materials.delta_scatter``: each event picks reflection or refraction by
its Fresnel weight, so the power is only tinted) and are stored where they first meet a non-delta
surface, if a delta event came before. A refraction also scales the power by 1 / eta^2 (eta: the IOR
ratio crossed): the camera paths carry radiance through glass unscaled, as Cycles does, and photons
must be their adjoint (else a surface inside glass, the floor under an open glass block, gets eta^2 =
2.25 times the caustic Cycles shows; through a slab the two factors cancel). A photon whose first
hit is not a delta surface carries direct light, which next-event estimation already has: it is
dropped.

Each photon's power is the flux it stands for: the light's emitted radiant intensity (or radiance
times area) over its sampling density, divided by the photons shot. Emitters: area lights (one
sided, Lambertian), point and spot lights (from their centre), suns (a disk across the delta
objects' bounding sphere), emissive triangles (two sided). A sun's photons start beyond the whole
scene, not only outside the target, so that walls and roofs block them as they block the sun. The
world is not shot: light from the world through glass stays with the gathers (``integrator.paths``).
Shooting it (its directions as next-event estimation draws them, through a disk across the target)
was tried on the product shot (a glass drop under a studio HDRI, F12 128 x 128 against Cycles 1024
spp): relMSE 0.0821 -> 0.0843, the mean 0.998 -> 0.995 (the later vertices' table shades a caustic as
diffuse, and the paths' glossy bounces had carried the sky's), for 15.8 s of photons a pass.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import materials as bsdf
from ..lights import MESH_LIGHT, spot_attenuation
from ..sampling import concentric_disk, dot, luminance, normalize, to_world, uniform_cone
from ..scene import AREA, ELLIPSE, POINT, SPOT, SUN
from ..surface import surface_at
from ..tracer import offset_origin


@dataclass
class Photons:
    """Stored photons, one row each (float32): where, on which side, from where, how much."""

    position: np.ndarray   # (n, 3)
    normal: np.ndarray     # (n, 3) geometric normal on the side the photon arrived from
    direction: np.ndarray  # (n, 3) unit, towards where the photon came from (omega_i)
    power: np.ndarray      # (n, 3) flux (W), RGB
    # (n, 3) int16: the photon's delta events (all; reflections and refractions but the first, the
    # one nearest the light): what a camera path that finds it spends of Cycles' bounce limits
    # (``CausticCache.estimate``: the path gives emission only at a vertex past a limit, so the
    # event nearest the light, which only leads to the light, counts in the total alone)
    events: np.ndarray = None

    def __post_init__(self):
        if self.events is None:
            self.events = np.zeros((len(self.position), 3), np.int16)

    @staticmethod
    def empty():
        z = np.zeros((0, 3), np.float32)
        return Photons(z, z, z, z)

    def __len__(self):
        return len(self.position)

    @staticmethod
    def concat(parts):
        parts = [p for p in parts if len(p)]
        if not parts:
            return Photons.empty()
        return Photons(*(np.concatenate([getattr(p, f) for p in parts]).astype(np.float32)
                         for f in ("position", "normal", "direction", "power")),
                       events=np.concatenate([p.events for p in parts]).astype(np.int16))


@dataclass
class Target:
    """The bounding sphere of the scene's delta (mirror, glass) triangles: where photons are aimed."""

    center: np.ndarray
    radius: float
    reach: float = 0.0  # from the centre to the farthest corner of the whole scene's box (a sun's photons start beyond)

    @staticmethod
    def of(ctx):
        """The delta triangles' bounding sphere, or None for a scene without any."""
        scene = ctx.scene
        if scene.triangle_count == 0:
            return None
        delta = ctx.materials.delta[scene.material_index]
        if not delta.any():
            return None
        pts = scene.triangles[delta].reshape(-1, 3).astype(np.float64)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if len(pts) == 0:
            return None
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        c = 0.5 * (lo + hi)
        r = float(np.sqrt(((pts - c) ** 2).sum(axis=1).max()))
        return Target(c, max(r * 1.001, 1e-6), _reach(scene, c))


def _reach(scene, center):
    """The distance from ``center`` to the farthest corner of the scene's box (``SceneModel.bounds``); 0
    where that box is not finite (a sun's photons then start just outside the target, as before)."""
    box = scene.bounds()
    if box is None or not (np.isfinite(box[0]).all() and np.isfinite(box[1]).all()):
        return 0.0
    corners = np.stack(np.meshgrid(*zip(*box), indexing="ij"), axis=-1).reshape(-1, 3).astype(np.float64)
    return float(np.sqrt(((corners - center) ** 2).sum(axis=1)).max())


def shootable(ctx):
    """The light ids photons are shot from (explicit lights of non-zero power, the emissive triangles)."""
    return [i for i in ctx.lights.ids if i >= 0 or i == MESH_LIGHT]


def _cone_toward(q, target, u1, u2):
    """Directions from points q (n, 3) into the cone around the target sphere; (wi, solid angle)
    (the whole sphere of directions, 4 pi, from a point inside it)."""
    to_c = target.center[None] - q
    dist = np.sqrt(np.maximum(dot(to_c, to_c), 1e-30))
    axis = to_c / dist[:, None]
    sin_max = np.minimum(target.radius / dist, 1.0)
    inside = sin_max >= 0.999999
    cos_max = np.where(inside, -1.0, np.sqrt(np.maximum(1.0 - sin_max * sin_max, 0.0)))
    wi = to_world(uniform_cone(u1, u2, cos_max).astype(np.float64), axis)
    omega = 2.0 * np.pi * (1.0 - cos_max)
    return normalize(wi), omega


def emit(ctx, light_id, n, target, rng):
    """``n`` photon rays from light ``light_id`` aimed at ``target``: (origins, directions, power per
    photon (n, 3) before dividing by the photon count of the whole pass)."""
    L = ctx.lights.lights
    u = rng.random((n, 4))
    if light_id == MESH_LIGHT:
        ls = ctx.lights
        idx = np.minimum(np.searchsorted(ls.mesh_cdf, u[:, 0], side="right"), len(ls.mesh_cdf) - 1)
        su, w2 = np.sqrt(u[:, 1]), rng.random(n)
        b1, b2 = su * (1 - w2), su * w2  # uniform on the triangle
        v = ls.mesh_v[idx]
        q = v[:, 0] * (1 - b1 - b2)[:, None] + v[:, 1] * b1[:, None] + v[:, 2] * b2[:, None]
        wi, omega = _cone_toward(q, target, u[:, 2], u[:, 3])
        cos_l = np.abs(dot(wi, ls.mesh_n[idx]))  # two-sided
        power = ls.mesh_le[idx] * (cos_l * ls.mesh_area[idx] / ls.mesh_pmf[idx] * omega)[:, None]
        side = np.where(dot(wi, ls.mesh_n[idx]) > 0, 1.0, -1.0)[:, None]
        return offset_origin(q.astype(np.float32), (ls.mesh_n[idx] * side).astype(np.float32), wi), wi, power
    kind = int(L.kind[light_id])
    if kind == AREA:
        c = L.position[light_id].astype(np.float64)
        U, V = L.axis_u[light_id].astype(np.float64), L.axis_v[light_id].astype(np.float64)
        if L.shape[light_id] == ELLIPSE:
            x, y = concentric_disk(u[:, 0], u[:, 1])
            x, y = 0.5 * x, 0.5 * y
        else:
            x, y = u[:, 0] - 0.5, u[:, 1] - 0.5
        q = c[None] + x[:, None] * (L.size_u[light_id] * U) + y[:, None] * (L.size_v[light_id] * V)
        wi, omega = _cone_toward(q, target, u[:, 2], u[:, 3])
        cos_l = np.maximum(dot(wi, np.broadcast_to(L.direction[light_id].astype(np.float64), wi.shape)), 0.0)
        power = ctx.lights.radiance[light_id][None, :] * (cos_l * ctx.lights.area[light_id] * omega)[:, None]
        return q.astype(np.float32), wi, power
    if kind in (POINT, SPOT):
        q = np.broadcast_to(L.position[light_id].astype(np.float64), (n, 3))
        wi, omega = _cone_toward(q, target, u[:, 2], u[:, 3])
        intensity = L.power[light_id].astype(np.float64) / (4.0 * np.pi)
        att = np.ones(n)
        if kind == SPOT:
            axis = np.broadcast_to(L.direction[light_id].astype(np.float64), wi.shape)
            att = spot_attenuation(dot(wi, axis), float(L.spot_size[light_id]), float(L.spot_blend[light_id]))
        return q.astype(np.float32), wi, intensity[None, :] * (att * omega)[:, None]
    if kind == SUN:
        d = normalize(L.direction[light_id].astype(np.float64)[None])[0]
        x, y = concentric_disk(u[:, 0], u[:, 1])
        basis = to_world(np.stack([x, y, np.zeros(n)], axis=1), np.broadcast_to(d, (n, 3)))
        far = max(target.reach, target.radius) * 1.01 + 1.0  # (beyond the whole scene: walls block it)
        q = target.center[None] + basis * target.radius - d[None] * far
        wi = np.broadcast_to(d, (n, 3)).copy()
        half = 0.5 * float(L.angle[light_id])
        if half > 1e-6:
            wi = normalize(to_world(uniform_cone(u[:, 2], u[:, 3], np.cos(half)), wi))
        power = np.broadcast_to(L.power[light_id].astype(np.float64) * np.pi * target.radius ** 2, (n, 3))
        return q.astype(np.float32), wi, power
    raise ValueError(f"unknown light kind {kind}")


def trace(ctx, st, o, d, power, rng):
    """Follow photon rays through delta events; the photons stored where a chain of at least one
    delta event meets a non-delta surface (the bounce limits are the camera chain's)."""
    o = np.asarray(o, np.float32)
    d = normalize(np.asarray(d, np.float64)).astype(np.float32)
    beta = np.asarray(power, np.float32)
    ngl = np.zeros(len(o), np.int32)
    ntr = np.zeros(len(o), np.int32)
    first_refr = np.zeros(len(o), np.bool_)  # the event nearest the light refracted
    out = []
    depth = 0
    while len(o):
        hits = ctx.tracer.intersect(o, d)
        sel = np.nonzero(hits.hit)[0]
        if len(sel) == 0:
            break
        s = surface_at(ctx, o, d, hits, sel)
        tab, rows = s.lobes(ctx.materials)
        is_delta = tab.delta[rows]
        stop = np.nonzero(~is_delta)[0]
        if depth > 0 and len(stop):
            g = sel[stop]
            fr = first_refr[g]
            events = np.stack([np.full(len(g), depth), ngl[g] - ~fr, ntr[g] - fr], axis=1).astype(np.int16)
            out.append(Photons(s.p[stop], s.ng[stop], s.wo[stop], beta[g], events))
        dl = np.nonzero(is_delta)[0]
        if len(dl) == 0:
            break
        g = sel[dl]
        dirs, tint, refr = bsdf.delta_scatter(tab, rows[dl], s.ng_raw[dl], s.ns_raw[dl], d[g],
                                              rng.random(len(dl)).astype(np.float32))
        ngl[g] += ~refr
        ntr[g] += refr
        if depth == 0:
            first_refr[g] = refr
        # the adjoint of the camera paths' refraction, which carries radiance unscaled (as Cycles does):
        # flux into a denser medium counts 1 / eta^2 of itself, out of it eta^2
        eta = bsdf.ior_ratio(tab, rows[dl], s.ng_raw[dl], d[g])
        tint = np.where(refr[:, None], tint / (eta * eta)[:, None], tint)
        ok = (ngl[g] <= st.glossy_bounces) & (ntr[g] <= st.transmission_bounces) & (depth < st.max_bounces)
        keep = g[ok]
        o = offset_origin(s.p[dl[ok]], s.ng_raw[dl[ok]], dirs[ok])
        d = dirs[ok]
        beta = beta[keep] * tint[ok]
        live = luminance(beta) > 0
        o, d, beta = o[live], d[live], beta[live]
        ngl, ntr, first_refr = ngl[keep][live], ntr[keep][live], first_refr[keep][live]
        depth += 1
    return Photons.concat(out)


def shoot(ctx, st, count, target, rng, batch=1 << 16):
    """One pass of ``count`` photons over the shootable lights (shared out by their power toward the
    target). Returns the stored photons (their power already divided by the pass's photon count)."""
    ids = shootable(ctx)
    if not ids or target is None or count <= 0:
        return Photons.empty()
    # each light's share: its flux toward the target, estimated with a few photons
    probe = []
    for i in ids:
        _, _, p = emit(ctx, i, 256, target, rng)
        probe.append(max(float(luminance(p.astype(np.float32)).mean()), 0.0))
    probe = np.asarray(probe)
    if probe.sum() <= 0:
        return Photons.empty()
    share = probe / probe.sum()
    parts = []
    for i, frac in zip(ids, share):
        k = int(round(count * frac))
        if k == 0:
            continue
        for a in range(0, k, batch):
            m = min(batch, k - a)
            o, d, p = emit(ctx, i, m, target, rng)
            parts.append(trace(ctx, st, o, d, (p / k).astype(np.float32), rng))
    return Photons.concat(parts)
