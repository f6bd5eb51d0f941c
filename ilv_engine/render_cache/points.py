"""The render cache's points (Walter, Drettakis, Parker 1999, section 3): shaded world-space samples.

Each point keeps its world position, its radiance, its age (one byte, 0 when
just computed; evicted at 255), the ILV interpolation weight W it was shaded with
(paper section 4.4: low W raises the pixel's priority), the object it lies on, and
the geometric normal of the side it was seen from (a point seen later from behind
its surface is the other side of a thin wall: reprojection drops it).
"""
from __future__ import annotations

import numpy as np

from .. import jit

MAX_AGE = 255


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
        self.alive = np.zeros(self.capacity, bool)

    def __len__(self):
        return int(self.alive.sum())

    def add(self, position, radiance, weight=None, obj=None, view=-1, normal=None):
        """Store new points (age 0); they replace dead points first, then the oldest. Returns their slots."""
        n = len(position)
        if n == 0:
            return np.zeros(0, np.int64)
        if n > self.capacity:
            position, radiance = position[-self.capacity:], radiance[-self.capacity:]
            weight = None if weight is None else weight[-self.capacity:]
            obj = None if obj is None else obj[-self.capacity:]
            normal = None if normal is None else normal[-self.capacity:]
            n = self.capacity
        if jit.enabled():
            slots = np.empty(n, np.int64)
            _free_then_oldest_kernel(self.alive, self.age, slots)
        else:
            free = np.nonzero(~self.alive)[0]
            if len(free) >= n:
                slots = free[:n]
            else:
                alive = np.nonzero(self.alive)[0]
                oldest = alive[np.argsort(-self.age[alive].astype(np.int16), kind="stable")[:n - len(free)]]
                slots = np.concatenate([free, oldest])
        if jit.enabled() and weight is not None and obj is None and normal is not None:  # the viewport's case
            _store_kernel(slots, np.asarray(position, np.float32), np.asarray(radiance, np.float32),
                          np.asarray(weight, np.float32), np.asarray(normal, np.float32), int(view),
                          self.position, self.radiance, self.age, self.weight, self.object, self.normal,
                          self.samples, self.view, self.mixed, self.alive)
            return slots
        self.position[slots] = position
        self.radiance[slots] = radiance
        self.age[slots] = 0
        self.weight[slots] = 1.0 if weight is None else weight
        self.object[slots] = -1 if obj is None else obj
        self.normal[slots] = 0.0 if normal is None else normal
        self.samples[slots] = 1
        self.view[slots] = view
        self.mixed[slots] = False
        self.alive[slots] = True
        return slots

    def grow_older(self, slots=None, amount=1):
        """Age points (all live ones, or ``slots``); those reaching MAX_AGE are evicted."""
        if slots is None and jit.enabled():
            _grow_older_kernel(self.alive, self.age, int(amount), MAX_AGE)
            return
        idx = np.nonzero(self.alive)[0] if slots is None else np.asarray(slots)
        a = self.age[idx].astype(np.int16) + int(amount)
        self.age[idx] = np.minimum(a, MAX_AGE).astype(np.uint8)
        self.alive[idx[a >= MAX_AGE]] = False

    def invalidate(self, mask):
        """Drop points (e.g. those on an edited object, or near an edit)."""
        self.alive &= ~np.asarray(mask, bool)

    def clear(self):
        self.alive[:] = False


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
def _store_kernel(slots, position, radiance, weight, normal, view, P_position, P_radiance, P_age, P_weight,
                  P_object, P_normal, P_samples, P_view, P_mixed, P_alive):
    """``add``'s stores in one pass over the new points (no object id: -1)."""
    for k in range(slots.shape[0]):
        i = slots[k]
        for c in range(3):
            P_position[i, c] = position[k, c]
            P_radiance[i, c] = radiance[k, c]
            P_normal[i, c] = normal[k, c]
        P_age[i] = 0
        P_weight[i] = weight[k]
        P_object[i] = -1
        P_samples[i] = 1
        P_view[i] = view
        P_mixed[i] = False
        P_alive[i] = True


@jit.kernel
def _grow_older_kernel(alive, age, amount, max_age):
    for i in range(alive.shape[0]):
        if alive[i]:
            a = np.int64(age[i]) + amount
            if a >= max_age:
                age[i] = max_age
                alive[i] = False
            else:
                age[i] = a
