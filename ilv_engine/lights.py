"""Light sources in Cycles' units, sampled for next-event estimation.

Conventions (checked against Cycles' source, see README "Units"):

* point light of power P and radius r: radiance ``P / (4 pi) / (pi r^2)``, i.e.
  radiant intensity P / (4 pi) W/sr. With "Soft Falloff" (Cycles' default) the
  emitter is a Lambertian disk of radius r facing the shading point (on-axis
  irradiance P / (4 pi (d^2 + r^2))); without it, a sphere. r = 0 is a true point.
  Lights are hidden from camera rays unless the object's camera visibility is on.
* spot light: a point light times ``smoothstep((cos a - cos(size/2)) / ((1 - cos(size/2)) * blend))``,
  not renormalized by the cone.
* area light of power P and area A: one-sided Lambertian emitter of radiance
  ``P / (pi A)`` (A = sx sy for rectangles, pi/4 sx sy for ellipses), emitting along the light's -Z.
* sun of strength S and angular diameter a: radiance ``S / (pi sin^2(a/2))`` over the
  cone of half-angle a/2, so the irradiance on a surface facing it is S.
* emissive triangles: two-sided emitters of their material's emission (colour x strength).
* the world (``environment.Environment``): an image world is a light at infinity, importance
  sampled over its map (light id ``ENV_LIGHT``); a constant world is not a light (Cycles disables
  the background light of a world that does not vary with direction): rays that escape collect it.

``sample`` returns for each shading point a direction, the distance to the
sample point and ``Le * cos_l / (dist^2 pdf_area)`` (the estimator of the
incident radiance without the receiver's BSDF and cosine).
"""
from __future__ import annotations

import numpy as np

from . import jit
from .environment import Environment
from .sampling import concentric_disk, dot, luminance, to_world, uniform_cone
from .scene import AREA, ELLIPSE, POINT, SPOT, SUN

INV_4PI = 1.0 / (4.0 * np.pi)
MESH_LIGHT = -1  # light id of the emissive-triangle group
ENV_LIGHT = -2   # light id of an importance-sampled world


def spot_attenuation(cos_angle, spot_size, spot_blend):
    cos_half = np.cos(spot_size * 0.5)
    smooth = (1.0 - cos_half) * spot_blend
    x = np.where(smooth > 0, (cos_angle - cos_half) / np.maximum(smooth, 1e-12), np.where(cos_angle >= cos_half, 1.0, 0.0))
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


class LightSet:
    """The scene's lights prepared for sampling and for being hit by rays."""

    def __init__(self, scene, material_table):
        self.lights = scene.lights
        L = self.lights
        area = np.where(L.shape == ELLIPSE, np.pi / 4, 1.0) * L.size_u * L.size_v
        self.area = np.maximum(area, 1e-12).astype(np.float32)
        # Radiance of each emitter (per light, RGB) in Cycles' units.
        sphere_area = np.pi * np.maximum(L.radius, 1e-12) ** 2
        self.radiance = np.zeros((len(L), 3), np.float32)
        is_pt = (L.kind == POINT) | (L.kind == SPOT)
        self.radiance[is_pt] = (L.power[is_pt] * INV_4PI) / sphere_area[is_pt, None]
        is_area = L.kind == AREA
        self.radiance[is_area] = L.power[is_area] / (np.pi * self.area[is_area, None])
        # a strong light of a tiny radius or area stays finite (the largest float32)
        with np.errstate(over="ignore"):
            np.minimum(self.radiance, np.finfo(np.float32).max, out=self.radiance)
        self.ids = [i for i in range(len(L)) if luminance(L.power[i:i + 1])[0] > 0]
        # Emissive triangles.
        emission = material_table.emission[scene.material_index] if scene.triangle_count else np.zeros((0, 3))
        emissive = np.nonzero(luminance(emission.astype(np.float32)) > 0)[0] if len(emission) else np.zeros(0, int)
        self.mesh_tris = emissive
        if len(emissive):
            t = scene.triangles[emissive].astype(np.float64)
            cross = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
            tri_area = 0.5 * np.linalg.norm(cross, axis=1)
            self.mesh_v = t
            self.mesh_n = cross / np.maximum(2 * tri_area[:, None], 1e-30)
            self.mesh_area = tri_area
            self.mesh_le = emission[emissive].astype(np.float32)
            w = tri_area * luminance(self.mesh_le)
            self.mesh_cdf = np.cumsum(w) / w.sum()
            self.mesh_pmf = w / w.sum()
            self.ids.append(MESH_LIGHT)
        # The world: seen by escaping rays, and a light of its own when it is an image
        self.environment = Environment.from_scene(scene)
        if self.environment.importance_sampled:
            self.ids.append(ENV_LIGHT)

    @property
    def samples_environment(self):
        """Whether next-event estimation covers the world (then only camera rays and rays after
        delta events collect it when they escape)."""
        return ENV_LIGHT in self.ids

    def __len__(self):
        return len(self.ids)

    # -- next-event estimation ------------------------------------------------------
    def sample(self, light_id, p, u1, u2, per_point=1):
        """Sample light ``light_id`` (a sun, an area light, the emissive triangles or the world)
        from points ``p`` (n, 3). Returns (wi, dist, contribution); the world's dist is inf.

        ``per_point`` k > 1: ``p`` holds each point once and (u1, u2) k numbers per point (the
        point's samples one after another); the results are per sample. Point and spot lights
        are sampled inside next-event estimation's kernel (:func:`point_sample_kernel`).
        """
        L = self.lights
        if light_id >= 0 and int(L.kind[light_id]) in (POINT, SPOT):
            raise ValueError("point and spot lights are sampled by point_sample_kernel")
        if light_id == ENV_LIGHT:
            wi, dist, le, pdf = self.sample_environment(u1, u2)
            return wi, dist, (le / np.maximum(pdf, np.float32(1e-30))[:, None]).astype(np.float32)
        if per_point > 1:
            p = np.repeat(p, int(per_point), axis=0)
        if light_id == MESH_LIGHT:
            return self._sample_mesh(p, u1, u2)
        kind = int(L.kind[light_id])
        n = len(p)
        if kind == SUN:
            half = 0.5 * float(L.angle[light_id])
            axis = np.broadcast_to(-L.direction[light_id], (n, 3)).astype(np.float32)
            if half > 1e-6:
                wi = to_world(uniform_cone(u1, u2, np.cos(half)).astype(np.float32), axis)
                scale = 2.0 * (1.0 - np.cos(half)) / np.sin(half) ** 2  # L / pdf over S
            else:
                wi, scale = axis.copy(), 1.0
            contrib = np.broadcast_to(L.power[light_id] * scale, (n, 3)).astype(np.float32)
            return wi, np.full(n, np.inf, np.float32), contrib
        if kind == AREA:
            c = L.position[light_id].astype(np.float64)
            U, V = L.axis_u[light_id].astype(np.float64), L.axis_v[light_id].astype(np.float64)
            if L.shape[light_id] == ELLIPSE:
                x, y = concentric_disk(u1, u2)
                x, y = 0.5 * x, 0.5 * y
            else:
                x, y = u1 - 0.5, u2 - 0.5
            q = c[None] + x[:, None] * (L.size_u[light_id] * U) + y[:, None] * (L.size_v[light_id] * V)
            to_q = q - p
            d2 = np.maximum(dot(to_q, to_q), 1e-12)
            d = np.sqrt(d2)
            wi = to_q / d[:, None]
            cos_l = -dot(wi, np.broadcast_to(L.direction[light_id].astype(np.float64), wi.shape))
            g = np.where(cos_l > 0, cos_l, 0.0) * self.area[light_id] / d2
            contrib = self.radiance[light_id][None, :] * g[:, None]
            return wi.astype(np.float32), (d * (1 - 1e-4)).astype(np.float32), contrib.astype(np.float32)
        raise ValueError(f"unknown light kind {kind}")

    def sample_environment(self, u1, u2):
        """Directions toward the world for numbers (u1, u2): (wi, dist = inf, radiance Le, pdf in
        solid angle), one per number (the world does not depend on the point)."""
        wi, pdf = self.environment.sample(u1, u2)
        le = self.environment.radiance(wi)
        return wi, np.full(len(wi), np.inf, np.float32), le, pdf

    def _sample_mesh(self, p, u1, u2):
        # Pick a triangle with u1 (rescaled so the remainder stays uniform), a point with (u1', u2).
        idx = np.minimum(np.searchsorted(self.mesh_cdf, u1, side="right"), len(self.mesh_cdf) - 1)
        lo = np.where(idx > 0, self.mesh_cdf[np.maximum(idx - 1, 0)], 0.0)
        u1r = np.clip((u1 - lo) / np.maximum(self.mesh_pmf[idx], 1e-30), 0, 1)
        su = np.sqrt(u1r)
        b1, b2 = su * (1 - u2), su * u2
        v = self.mesh_v[idx]
        q = v[:, 0] * (1 - b1 - b2)[:, None] + v[:, 1] * b1[:, None] + v[:, 2] * b2[:, None]
        to_q = q - p
        d2 = np.maximum(dot(to_q, to_q), 1e-12)
        d = np.sqrt(d2)
        wi = to_q / d[:, None]
        cos_l = np.abs(dot(wi, self.mesh_n[idx]))
        pdf_area = self.mesh_pmf[idx] / self.mesh_area[idx]
        contrib = self.mesh_le[idx] * (cos_l / (d2 * pdf_area))[:, None]
        return wi.astype(np.float32), (d * (1 - 1e-4)).astype(np.float32), contrib.astype(np.float32)

    # -- lights seen by rays ------------------------------------------------------------
    def intersect(self, o, d, tmax, camera_ray=False):
        """Radiance of explicit lights (point/spot disks or spheres, area lights) hit before ``tmax``.

        Lights do not occlude (Cycles lets rays pass through them); several lights
        along one ray add up. Camera rays see only lights whose camera visibility is on.
        """
        n = len(o)
        out = np.zeros((n, 3), np.float32)
        L = self.lights
        for i in self.ids:
            if i < 0 or (camera_ray and not L.camera_visible[i]):  # triangles and the world: not here
                continue
            kind = int(L.kind[i])
            if kind in (POINT, SPOT) and L.radius[i] > 0:
                r = float(L.radius[i])
                oc = o - L.position[i][None]
                b = dot(oc, d)
                if L.soft_falloff[i]:
                    # disk facing the ray origin: the plane through the centre, normal to (c - o)
                    dist_c = np.sqrt(np.maximum(dot(oc, oc), 1e-24))
                    cos_c = -b / dist_c
                    t = dist_c / np.where(cos_c > 1e-9, cos_c, 1e-9)
                    q = oc + d * t[:, None]
                    ok = (cos_c > 1e-9) & (dot(q, q) <= r * r)
                else:
                    c = dot(oc, oc) - r * r
                    disc = b * b - c
                    ok = disc > 0
                    t = -b - np.sqrt(np.maximum(disc, 0))
                hit = ok & (t > 1e-6) & (t < tmax)
                if hit.any():
                    le = np.broadcast_to(self.radiance[i], (n, 3))
                    if kind == SPOT:
                        cos_a = dot(d, np.broadcast_to(L.direction[i], d.shape))
                        le = le * spot_attenuation(-cos_a, L.spot_size[i], L.spot_blend[i])[:, None]
                    out[hit] += le[hit]
            elif kind == AREA:
                nrm = L.direction[i]
                denom = d @ nrm
                t = ((L.position[i] - o) @ nrm) / np.where(np.abs(denom) > 1e-12, denom, 1e-12)
                front = denom < 0  # the ray travels against the emitting axis: it sees the emitting face
                q = o + d * t[:, None] - L.position[i][None]
                x = (q @ L.axis_u[i]) / L.size_u[i]
                y = (q @ L.axis_v[i]) / L.size_v[i]
                if L.shape[i] == ELLIPSE:
                    inside = x * x + y * y <= 0.25
                else:
                    inside = (np.abs(x) <= 0.5) & (np.abs(y) <= 0.5)
                hit = front & inside & (t > 1e-6) & (t < tmax)
                out[hit] += self.radiance[i]
        return out

    def emitting_triangles_mask(self, triangle_count):
        mask = np.zeros(triangle_count, bool)
        mask[self.mesh_tris] = True
        return mask



# -- point and spot lights, one sample at a time (``jit``; next-event estimation's kernel) --

@jit.helper
def point_sample_kernel(px, py, pz, u1, u2, c, r, soft, spot, direction, spot_size, spot_blend, intensity,
                        radiance):
    """One sample of a point or spot light from the point (px, py, pz), float32. Returns
    (wx, wy, wz, dist, cr, cg, cb): the direction, the distance and ``Le cos_l / (dist^2 pdf_area)``.

    Radius r > 0 with soft falloff: a disk of radius r facing the point, uniform in area
    (L cos_l A / t^2); without it a sphere, sampled uniformly in the cone it subtends (a point
    inside the sphere sees a point light); r = 0: a true point. A spot light multiplies by
    :func:`spot_attenuation`'s smoothstep.
    """
    one = np.float32(1.0)
    tx, ty, tz = c[0] - px, c[1] - py, c[2] - pz
    d2 = max(tx * tx + ty * ty + tz * tz, np.float32(1e-12))
    d = np.sqrt(d2)
    ax, ay, az = tx / d, ty / d, tz / d
    # orthonormal_basis (Duff et al. 2017)
    sign = one if az >= 0 else -one
    a = -one / (sign + az)
    b = ax * ay * a
    t0, t1, t2_ = one + sign * ax * ax * a, sign * b, -sign * ax
    b0, b1, b2 = b, sign + ay * ay * a, -ay
    if r > 0 and soft:
        # concentric_disk
        ca, cb = np.float32(2.0) * u1 - one, np.float32(2.0) * u2 - one
        if ca == 0 and cb == 0:
            rr, phi = np.float32(0.0), np.float32(0.0)
        elif abs(ca) > abs(cb):
            rr, phi = ca, np.float32(np.pi / 4) * (cb / ca)
        else:
            rr, phi = cb, np.float32(np.pi / 2) - np.float32(np.pi / 4) * (ca / cb)
        x, y = rr * np.cos(phi) * np.float32(r), rr * np.sin(phi) * np.float32(r)
        qx = x * t0 + y * b0 + d * ax
        qy = x * t1 + y * b1 + d * ay
        qz = x * t2_ + y * b2 + d * az
        t2 = max(qx * qx + qy * qy + qz * qz, np.float32(1e-12))
        dist = np.sqrt(t2)
        wx, wy, wz = qx / dist, qy / dist, qz / dist
        cos_l = abs(wx * ax + wy * ay + wz * az)
        g = cos_l * np.float32(np.pi * r * r) / t2
        cr, cg, cb_ = radiance[0] * g, radiance[1] * g, radiance[2] * g
        dist = dist * np.float32(1 - 1e-4)
    elif r > 0 and d > r:
        cos_max = np.sqrt(one - min(np.float32(r * r) / d2, one))
        cos_t = one - u1 * (one - cos_max)
        sin_t = np.sqrt(min(max(one - cos_t * cos_t, np.float32(0.0)), one))
        phi = np.float32(2.0 * np.pi) * u2
        x, y = sin_t * np.cos(phi), sin_t * np.sin(phi)
        wx = x * t0 + y * b0 + cos_t * ax
        wy = x * t1 + y * b1 + cos_t * ay
        wz = x * t2_ + y * b2 + cos_t * az
        bb = wx * tx + wy * ty + wz * tz
        disc = max(bb * bb - (d2 - np.float32(r * r)), np.float32(0.0))
        dist = max(bb - np.sqrt(disc), np.float32(1e-6))
        solid = np.float32(2.0 * np.pi) * (one - cos_max)
        cr, cg, cb_ = solid * radiance[0], solid * radiance[1], solid * radiance[2]
    else:  # a true point, or inside the sphere
        wx, wy, wz, dist = ax, ay, az, d
        cr, cg, cb_ = intensity[0] / d2, intensity[1] / d2, intensity[2] / d2
    if spot:
        cos_a = -(wx * direction[0] + wy * direction[1] + wz * direction[2])
        cos_half = np.cos(spot_size * 0.5)
        smooth = (1.0 - cos_half) * spot_blend
        if smooth > 0:
            v = (cos_a - cos_half) / max(smooth, 1e-12)
        else:
            v = 1.0 if cos_a >= cos_half else 0.0
        v = min(max(v, 0.0), 1.0)
        att = np.float32(v * v * (3.0 - 2.0 * v))
        cr, cg, cb_ = cr * att, cg * att, cb_ * att
    return wx, wy, wz, dist, cr, cg, cb_


def point_light_params(lightset, light_id):
    """The arguments of ``point_sample_kernel`` after (px, py, pz, u1, u2), for one light."""
    L = lightset.lights
    return (L.position[light_id].astype(np.float32), float(L.radius[light_id]), bool(L.soft_falloff[light_id]),
            int(L.kind[light_id]) == SPOT, L.direction[light_id].astype(np.float64),
            float(L.spot_size[light_id]), float(L.spot_blend[light_id]),
            (L.power[light_id] * INV_4PI).astype(np.float32), lightset.radiance[light_id].astype(np.float32))
