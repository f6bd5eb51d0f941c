"""The render cache's points (Walter, Drettakis, Parker 1999, section 3): shaded world-space samples.

Each point keeps its world position, its radiance, its age (one byte, 0 when
just computed; evicted at 255), the ILV interpolation weight W it was shaded with
(paper section 4.4: low W raises the pixel's priority), the object it lies on, and
the geometric normal of the side it was seen from (a point seen later from behind
its surface is the other side of a thin wall: reprojection drops it), and its last
relative change (``relative_change``: how far its newest sample moved its pixel away from
what the pixel showed before; ``RenderSettings.priority_change`` raises the priority there).

Storing and aging are kernels (``jit``: a counting sort by age instead of an argsort of every
slot); their numpy definitions are the test oracle ``tests/core/oracles/render_cache.py``.
"""
from __future__ import annotations

import numpy as np

from .. import jit
from ..sampling import luminance

MAX_AGE = 255
CHANGE_FLOOR = 0.01  # the luminance added to the denominator of ``relative_change`` (dark pixels)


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
        self.radiance = np.zeros((self.capacity, 3), np.float32)
        self.age = np.full(self.capacity, MAX_AGE, np.uint8)
        self.weight = np.zeros(self.capacity, np.float32)
        self.object = np.full(self.capacity, -1, np.int32)
        self.normal = np.zeros((self.capacity, 3), np.float32)  # 0: no side (background points)
        self.samples = np.zeros(self.capacity, np.int32)  # samples averaged into the point (still camera)
        self.view = np.full(self.capacity, -1, np.int64)   # id of the camera view the point was computed for
        self.mixed = np.zeros(self.capacity, bool)  # refined with samples of another surface (a silhouette)
        self.change = np.zeros(self.capacity, np.float32)  # the newest sample's relative_change
        self.alive = np.zeros(self.capacity, bool)

    def __len__(self):
        return int(self.alive.sum())

    def add(self, position, radiance, weight=None, obj=None, view=-1, normal=None, change=None):
        """Store new points (age 0); they replace dead points first, then the oldest. Returns their slots.
        ``change``: each one's ``relative_change`` against what its pixel showed (0 by default)."""
        n = len(position)
        if n == 0:
            return np.zeros(0, np.int64)
        if n > self.capacity:
            position, radiance = position[-self.capacity:], radiance[-self.capacity:]
            weight = None if weight is None else weight[-self.capacity:]
            obj = None if obj is None else obj[-self.capacity:]
            normal = None if normal is None else normal[-self.capacity:]
            change = None if change is None else change[-self.capacity:]
            n = self.capacity
        slots = np.empty(n, np.int64)
        _free_then_oldest_kernel(self.alive, self.age, slots)
        f32 = np.float32
        _store_kernel(slots, _rows(position, n, f32, 0.0, 3), _rows(radiance, n, f32, 0.0, 3), _rows(weight, n, f32, 1.0),
                      _rows(obj, n, np.int32, -1), _rows(normal, n, f32, 0.0, 3), _rows(change, n, f32, 0.0),
                      int(view), self.position, self.radiance, self.age, self.weight, self.object, self.normal,
                      self.samples, self.view, self.mixed, self.alive, self.change)
        return slots

    def grow_older(self, slots=None, amount=1):
        """Age points (all live ones, or the live ones among ``slots``); those reaching MAX_AGE are evicted."""
        every = slots is None
        slots = np.zeros(0, np.int64) if every else np.ascontiguousarray(slots, np.int64).ravel()
        _grow_older_kernel(self.alive, self.age, slots, every, int(amount), MAX_AGE)

    def refine(self, slot, view, eye, position, radiance, weight):
        """A still camera's new samples averaged into the points they land on (progressive
        refinement: each point's radiance is the mean of its samples).

        ``slot``: the point shown in each sample's pixel (-1: none). Only a point computed for this
        ``view`` is refined: one reprojected from another view that won the pixel lies on whatever
        surface that view saw (a wall the new sample may miss entirely). A sample of another surface
        than the point's (at a silhouette one hits the wall, one the background; told apart by the
        distance from the camera ``eye``) still refines it, but the point is marked mixed: its
        radiance no longer belongs to its position alone, and other views do not reproject it.
        Each refined point's ``change`` becomes its new sample's ``relative_change`` against its
        mean before (the value its pixel showed).
        Returns (which samples refined a point, the radiance to show for each sample)."""
        refine = (slot >= 0) & (self.view[np.maximum(slot, 0)] == view)
        if not refine.any():
            return refine, radiance
        s = slot[refine]
        old_d = np.linalg.norm(self.position[s] - eye, axis=1)
        new_d = np.linalg.norm(position[refine] - eye, axis=1)
        self.mixed[s] |= np.abs(new_d - old_d) > 0.01 * np.minimum(old_d, new_d)
        n = self.samples[s].astype(np.float32)
        self.change[s] = relative_change(radiance[refine], self.radiance[s])
        self.radiance[s] = (self.radiance[s] * n[:, None] + radiance[refine]) / (n + 1)[:, None]
        self.samples[s] = np.minimum(self.samples[s].astype(np.int64) + 1, 2 ** 31 - 1)
        self.age[s] = 0
        self.weight[s] = weight[refine]
        radiance = radiance.copy()
        radiance[refine] = self.radiance[s]
        return refine, radiance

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
def _store_kernel(slots, position, radiance, weight, obj, normal, change, view, P_position, P_radiance, P_age,
                  P_weight, P_object, P_normal, P_samples, P_view, P_mixed, P_alive, P_change):
    """``add``'s stores in one pass over the new points (age 0, one sample, not mixed, alive)."""
    for k in range(slots.shape[0]):
        i = slots[k]
        for c in range(3):
            P_position[i, c] = position[k, c]
            P_radiance[i, c] = radiance[k, c]
            P_normal[i, c] = normal[k, c]
        P_age[i] = 0
        P_weight[i] = weight[k]
        P_object[i] = obj[k]
        P_samples[i] = 1
        P_view[i] = view
        P_mixed[i] = False
        P_alive[i] = True
        P_change[i] = change[k]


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
