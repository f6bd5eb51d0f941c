"""The render cache's points (Walter, Drettakis, Parker 1999, section 3): shaded world-space samples.

Each point keeps its world position, its radiance, its age (one byte, 0 when
just computed; evicted at 255), the ILV interpolation weight W it was shaded with
(paper section 4.4: low W raises the pixel's priority), the object it lies on, and
the geometric normal of the side it was seen from (a point seen later from behind
its surface is the other side of a thin wall: reprojection drops it), and its last
relative change (``relative_change``: how far its newest sample moved its pixel away from
what the pixel showed before; ``RenderSettings.priority_change`` raises the priority there).

Accumulation (``accumulate``): a point that stays valid from frame to frame averages the new
samples that land on it, still camera or moving, as temporal accumulation does in real-time
renderers (SVGF, Schied et al. 2017; A-SVGF, Schied et al. 2018): ``radiance`` is the running
mean of ``samples`` samples (the count capped at ``N_MAX``, so that what changes later, such as
ILV records refined after the point was first shaded, still shows), ``m2`` Welford's sum of
squared deviations of their luminance, and a sample farther than ``K_SIGMA`` standard deviations
from the mean restarts the point (history rejection). A point on a view-dependent material
(``glossy``: a GGX lobe of non-negligible weight, or a delta mirror / glass, ``delta``) keeps
the direction it was first seen along (``view_dir``) and takes samples only from views within
S_dir of it; delta points take samples of their own view only.

Storing and aging are kernels (``jit``: a counting sort by age instead of an argsort of every
slot); their numpy definitions are the test oracle ``tests/core/oracles/render_cache.py``.
"""
from __future__ import annotations

import numpy as np

from .. import jit
from ..sampling import luminance

MAX_AGE = 255
CHANGE_FLOOR = 0.01  # the luminance added to the denominator of ``relative_change`` (dark pixels)
N_MAX = 64           # the count ``accumulate``'s running mean weights its newest sample by at least 1 / N_MAX
SAME_NORMAL = 0.95   # n_s . n_new at least this: the sample lies on the point's surface (``accumulate``)
REACH = 1.5          # ... and within REACH pixel footprints of it (footprints stretched by 1 / cos, see below)
MIN_COS = 0.25       # the stretch of a footprint on a surface seen at a grazing angle stops at 1 / MIN_COS
K_SIGMA = 4.0        # history rejection: a sample more than K_SIGMA standard deviations from the mean ...
REJECT_MIN = 8       # ... of a point of at least REJECT_MIN samples (fewer: the deviation is not known) ...
SIGMA_FLOOR = 0.1    # ... where the deviation is at least SIGMA_FLOOR x the mean's luminance + CHANGE_FLOOR
S_DIR = 0.95         # ``ilv.criteria.Criteria.s_dir``'s default (the session passes its settings' value)


def relative_change(new, old, shown=None):
    """(n,) float32 |lum(new) - lum(old)| / (lum(old) + CHANGE_FLOOR) of radiances (n, 3); 0 where
    ``shown`` (optional (n,) bool) is False (the pixel showed no point before)."""
    lo = luminance(old)
    c = (np.abs(luminance(new) - lo) / (np.abs(lo) + CHANGE_FLOOR)).astype(np.float32)
    return c if shown is None else np.where(shown, c, np.float32(0.0))


class PointCache:
    """A fixed-capacity struct of arrays; when full, the oldest points make room."""

    def __init__(self, capacity):
        self.capacity = int(capacity)
        self.position = np.zeros((self.capacity, 3), np.float32)
        self.radiance = np.zeros((self.capacity, 3), np.float32)  # the mean of its samples
        self.age = np.full(self.capacity, MAX_AGE, np.uint8)
        self.weight = np.zeros(self.capacity, np.float32)
        self.object = np.full(self.capacity, -1, np.int32)
        self.normal = np.zeros((self.capacity, 3), np.float32)  # 0: no side (background points)
        self.samples = np.zeros(self.capacity, np.int32)  # samples in the mean (at most N_MAX: ``accumulate``)
        self.m2 = np.zeros(self.capacity, np.float32)  # Welford's M2 of the samples' luminance
        self.view = np.full(self.capacity, -1, np.int64)   # id of the camera view that last sampled the point
        self.mixed = np.zeros(self.capacity, bool)  # refined with samples of another surface (a silhouette)
        self.change = np.zeros(self.capacity, np.float32)  # the newest sample's relative_change
        self.glossy = np.zeros(self.capacity, bool)  # a view-dependent material (GGX lobe of weight, or delta)
        self.delta = np.zeros(self.capacity, bool)   # a delta mirror or glass
        self.view_dir = np.zeros((self.capacity, 3), np.float32)  # unit eye-to-point direction when first sampled
        self.alive = np.zeros(self.capacity, bool)

    def __len__(self):
        return int(self.alive.sum())

    def add(self, position, radiance, weight=None, obj=None, view=-1, normal=None, change=None, glossy=None,
            delta=None, view_dir=None):
        """Store new points (age 0, one sample); they replace dead points first, then the oldest. Returns
        their slots. ``change``: each one's ``relative_change`` against what its pixel showed (0 by
        default); ``glossy``, ``delta`` (False by default) and ``view_dir`` (0: none) as the fields."""
        n = len(position)
        if n == 0:
            return np.zeros(0, np.int64)
        rows = [position, radiance, weight, obj, normal, change, glossy, delta, view_dir]
        if n > self.capacity:
            rows = [None if r is None else r[-self.capacity:] for r in rows]
            n = self.capacity
        position, radiance, weight, obj, normal, change, glossy, delta, view_dir = rows
        slots = np.empty(n, np.int64)
        _free_then_oldest_kernel(self.alive, self.age, slots)
        f32 = np.float32
        _store_kernel(slots, _rows(position, n, f32, 0.0, 3), _rows(radiance, n, f32, 0.0, 3), _rows(weight, n, f32, 1.0),
                      _rows(obj, n, np.int32, -1), _rows(normal, n, f32, 0.0, 3), _rows(change, n, f32, 0.0),
                      _rows(glossy, n, np.bool_, False), _rows(delta, n, np.bool_, False),
                      _rows(view_dir, n, f32, 0.0, 3), int(view), self.position, self.radiance, self.age,
                      self.weight, self.object, self.normal, self.samples, self.m2, self.view, self.mixed, self.alive,
                      self.change, self.glossy, self.delta, self.view_dir)
        return slots

    def resized(self, capacity):
        """A cache of ``capacity`` slots with this one's live points that are not mixed (a new viewport
        size: they start again from their means, one sample each)."""
        out = PointCache(capacity)
        keep = np.nonzero(self.alive & ~self.mixed)[0]
        slots = out.add(self.position[keep], self.radiance[keep], self.weight[keep], self.object[keep],
                        normal=self.normal[keep], glossy=self.glossy[keep], delta=self.delta[keep],
                        view_dir=self.view_dir[keep])
        # each keeps the view that last sampled it (an edit's ``since`` and the session's edit list read it)
        out.view[slots] = self.view[keep[len(keep) - len(slots):]]
        return out

    def grow_older(self, slots=None, amount=1):
        """Age points (all live ones, or the live ones among ``slots``); those reaching MAX_AGE are evicted."""
        every = slots is None
        slots = np.zeros(0, np.int64) if every else np.ascontiguousarray(slots, np.int64).ravel()
        _grow_older_kernel(self.alive, self.age, slots, every, int(amount), MAX_AGE)

    def accumulate(self, slot, view, still, eye, position, radiance, weight, obj=None, normal=None, direction=None,
                   footprint=None, s_dir=S_DIR, since=None):
        """Average new samples into the points they land on, for a still or a moving camera.

        ``slot``: the point shown in each sample's pixel (``Frame.point``; -1: none); ``view``: the
        id of the sample's camera view, ``still``: that camera has not moved since the last frame;
        ``eye``: its position (for the default directions). Each sample: its ``position`` (where its
        ray hit), ``radiance``, ILV weight, object id (-1: background, the default), the seen side's
        geometric ``normal`` (0: background, the default), its ray's unit ``direction`` (default:
        from ``eye``) and ``footprint``, the world size of its pixel at its depth
        (``samples.pixel_footprint``; 0 by default: only the very position).

        A sample is of the point's surface when it lies on the same object, n_s . n_new >= SAME_NORMAL
        (or both are background), within REACH footprints of it (the footprint divided by the
        cosine of the sample's ray and normal, at most 1 / MIN_COS: a pixel covers that much more
        of a surface seen at a grazing angle).

        * A still view's own point (computed or last sampled for ``view``) takes every sample of its
          pixel, as progressive refinement does: a sample of another surface (a silhouette) marks it
          mixed, its radiance no longer belongs to its position alone and other views do not
          reproject it (silhouettes are anti-aliased where the camera stays). (Until issue 14 a
          depth 1 % off the point's was "another surface": on a wall seen at a grazing angle, or
          seen from inside a room, two samples of one pixel differ more, and 29 % of a room's points
          were mixed after two samples each, holes in the next moving frame.)
        * Any other point takes a sample of its own surface only, not mixed, not delta, and for a
          glossy point along a direction within ``s_dir`` of its ``view_dir`` (ILV's S_dir criterion).

        The mean: Welford's update with the count capped at N_MAX for samples of other views (at
        the cap, m2 is scaled to keep its variance m2 / (n - 1) and the newest sample weighs
        1 / N_MAX: an exponential moving average); a still view's own samples are all averaged, so
        its image converges. A sample whose luminance is not finite is taken by no point. The position, too, becomes the mean of the samples' hit points (not
        for a mixed point): where the mean's light came from, the pixel's centre once a still
        view has sampled it all over. History rejection (A-SVGF): a sample of the point's own
        surface farther than K_SIGMA max(sigma, SIGMA_FLOOR lum + CHANGE_FLOOR) from the mean
        (sigma from m2, at least REJECT_MIN samples) drops the point; the sample starts a new one.
        Only a sample of another view is tested: a still view's own point keeps every sample (its
        scene has not changed, an edit starts a new view, and dropping its noise's tail would bias
        the mean and restart the point at the outlier: a point of one sample in a converging view).
        ``since`` (a view id, optional): points last sampled before it take no sample (a scene edit:
        their light may have changed; the session passes the first view after its last edit).
        Each point taking a sample gets age 0, the sample's W and ``view``, and ``change`` its
        ``relative_change`` against the mean before.
        Returns (which samples a point took, the radiance to show for each sample: the mean where
        taken)."""
        n = len(slot)
        f32 = np.float32
        position = _rows(position, n, f32, 0.0, 3)
        eye = np.ascontiguousarray(eye, f32).reshape(3)
        if direction is None:
            direction = position - eye
            direction /= np.maximum(np.linalg.norm(direction, axis=1), 1e-30)[:, None]
        accumulated = np.zeros(n, np.bool_)
        shown = _rows(radiance, n, f32, 0.0, 3).copy()
        _accumulate_kernel(np.ascontiguousarray(slot, np.int64), int(view), bool(still), position, shown,
                           _rows(weight, n, f32, 1.0), _rows(obj, n, np.int32, -1), _rows(normal, n, f32, 0.0, 3),
                           _rows(direction, n, f32, 0.0, 3), _rows(footprint, n, f32, 0.0), f32(s_dir), N_MAX,
                           np.iinfo(np.int64).min if since is None else int(since),
                           self.position, self.radiance, self.age, self.weight, self.object, self.normal,
                           self.samples, self.m2, self.view, self.mixed, self.alive, self.change, self.glossy,
                           self.delta, self.view_dir, accumulated)
        return accumulated, shown

    def invalidate(self, mask):
        """Drop points (e.g. those on an edited object, or near an edit)."""
        self.alive &= ~np.asarray(mask, bool)

    def clear(self):
        self.alive[:] = False


def _rows(values, n, dtype, default, width=None):
    """``values`` as n rows of ``dtype`` (C order), a scalar repeated, ``default`` where None."""
    shape = (n,) if width is None else (n, width)
    a = np.asarray(default if values is None else values, dtype)
    return np.ascontiguousarray(a if a.shape == shape else np.broadcast_to(a, shape))


@jit.kernel
def _free_then_oldest_kernel(alive, age, slots):
    """``add``'s slots: the dead ones in slot order, then the live ones oldest first (slot order
    among equal ages), as a counting sort over the 256 ages."""
    n = slots.shape[0]
    m = 0
    for i in range(alive.shape[0]):
        if m == n:
            return
        if not alive[i]:
            slots[m] = i
            m += 1
    count = np.zeros(256, np.int64)
    for i in range(alive.shape[0]):
        if alive[i]:
            count[age[i]] += 1
    start = np.zeros(256, np.int64)  # where each age's slots begin, oldest first
    at = m
    for a in range(255, -1, -1):
        start[a] = at
        at += count[a]
    for i in range(alive.shape[0]):
        if alive[i]:
            k = start[age[i]]
            if k < n:
                slots[k] = i
            start[age[i]] = k + 1


@jit.kernel
def _store_kernel(slots, position, radiance, weight, obj, normal, change, glossy, delta, view_dir, view, P_position,
                  P_radiance, P_age, P_weight, P_object, P_normal, P_samples, P_m2, P_view, P_mixed, P_alive, P_change,
                  P_glossy, P_delta, P_view_dir):
    """``add``'s stores in one pass over the new points (age 0, one sample, not mixed, alive)."""
    for k in range(slots.shape[0]):
        i = slots[k]
        for c in range(3):
            P_position[i, c] = position[k, c]
            P_radiance[i, c] = radiance[k, c]
            P_normal[i, c] = normal[k, c]
            P_view_dir[i, c] = view_dir[k, c]
        P_age[i] = 0
        P_weight[i] = weight[k]
        P_object[i] = obj[k]
        P_samples[i] = 1
        P_m2[i] = 0.0
        P_view[i] = view
        P_mixed[i] = False
        P_alive[i] = True
        P_change[i] = change[k]
        P_glossy[i] = glossy[k]
        P_delta[i] = delta[k]


@jit.helper
def _lum(rgb, i):
    """The luminance of row ``i`` of ``rgb`` (``sampling.luminance``'s weights)."""
    return rgb[i, 0] * np.float32(0.2126) + rgb[i, 1] * np.float32(0.7152) + rgb[i, 2] * np.float32(0.0722)


@jit.helper
def _distance(a, i, b, j):
    """|a[i] - b[j]| of rows of (n, 3) arrays."""
    d = np.float32(0.0)
    for c in range(3):
        d += (a[i, c] - b[j, c]) ** 2
    return np.sqrt(d)


@jit.helper
def _same_surface(i, s, position, normal, direction, footprint, P_position, P_normal):
    """Whether sample ``i`` lies on point ``s``'s surface (``accumulate``: normals and reach)."""
    ln = ls = dot = cos = np.float32(0.0)
    for c in range(3):
        ln += normal[i, c] ** 2
        ls += P_normal[s, c] ** 2
        dot += normal[i, c] * P_normal[s, c]
        cos += normal[i, c] * direction[i, c]
    if ln == 0 or ls == 0:
        stretch = np.float32(1.0)
        if ln != ls:  # one of them background
            return False
    else:
        ln, ls = np.sqrt(ln), np.sqrt(ls)
        if dot < np.float32(SAME_NORMAL) * ln * ls:
            return False
        stretch = np.float32(1.0) / max(abs(cos) / ln, np.float32(MIN_COS))
    return _distance(position, i, P_position, s) <= np.float32(REACH) * footprint[i] * stretch


@jit.kernel
def _accumulate_kernel(slot, view, still, position, radiance, weight, obj, normal, direction, footprint, s_dir,
                       n_max, since, P_position, P_radiance, P_age, P_weight, P_object, P_normal, P_samples, P_m2, P_view,
                       P_mixed, P_alive, P_change, P_glossy, P_delta, P_view_dir, accumulated):
    """``accumulate`` in one pass over the samples (their slots differ: one point wins one pixel);
    ``radiance`` becomes what each sample's pixel shows."""
    for i in range(slot.shape[0]):
        s = slot[i]
        if s < 0 or not P_alive[s] or P_view[s] < since:
            continue
        same = P_object[s] == obj[i] and _same_surface(i, s, position, normal, direction, footprint, P_position,
                                                       P_normal)
        other = not same  # (a still view's own point takes it all the same: a silhouette)
        own = still and P_view[s] == view
        if not own:
            if P_mixed[s] or P_delta[s] or other:
                continue
            if P_glossy[s]:
                c = np.float32(0.0)
                for k in range(3):
                    c += P_view_dir[s, k] * direction[i, k]
                if c < s_dir:
                    continue
        x, mean = _lum(radiance, i), _lum(P_radiance, s)
        if not np.isfinite(x):  # (a sample that is not a number: no point takes it, it stays a sample)
            continue
        n = np.int64(P_samples[s])
        plain = not other and not P_mixed[s]  # samples of one surface: their spread is the shading's noise
        if plain and not own and n >= REJECT_MIN:  # (a still view's own samples: all of them, unbiased)
            sigma = max(np.sqrt(max(P_m2[s], np.float32(0.0)) / np.float32(n - 1)),
                        np.float32(SIGMA_FLOOR) * abs(mean) + np.float32(CHANGE_FLOOR))
            if abs(x - mean) > np.float32(K_SIGMA) * sigma:
                P_alive[s] = False  # history rejected: the sample starts a new point
                continue
        m2 = P_m2[s]
        if n >= n_max and not own:  # forget one sample's worth, keeping the variance m2 / (n - 1)
            m2 = m2 * np.float32(n_max - 2) / np.float32(n - 1)
            n = n_max - 1
        n += 1
        inv = np.float32(1.0) / np.float32(n)
        for c in range(3):
            P_radiance[s, c] += (radiance[i, c] - P_radiance[s, c]) * inv
            if plain:
                P_position[s, c] += (position[i, c] - P_position[s, c]) * inv
            radiance[i, c] = P_radiance[s, c]
        P_m2[s] = m2 + (x - mean) * (x - _lum(P_radiance, s))
        P_samples[s] = n
        P_mixed[s] = P_mixed[s] or other
        P_change[s] = abs(x - mean) / (abs(mean) + np.float32(CHANGE_FLOOR))
        P_age[s] = 0
        P_weight[s] = weight[i]
        P_view[s] = view
        accumulated[i] = True


@jit.kernel
def _grow_older_kernel(alive, age, slots, every, amount, max_age):
    """Age the live points (all of them with ``every``, else those among ``slots``); evict at ``max_age``."""
    n = alive.shape[0] if every else slots.shape[0]
    for k in range(n):
        i = k if every else slots[k]
        if alive[i]:
            a = np.int64(age[i]) + amount
            if a >= max_age:
                age[i] = max_age
                alive[i] = False
            else:
                age[i] = a
