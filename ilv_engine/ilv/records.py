"""Indirect light vector records (paper sections 2.1 and 3), stored as arrays.

One record, computed at point B for the direction sigma it was seen from, holds

====================  =========  ====================================================
field                 shape      meaning
====================  =========  ====================================================
position              (3,) f32   x_B
normal                (3,) f32   n_B (shading normal, facing the viewer)
sigma                 (3,) f32   the incoming view direction (towards the viewer)
light_vector          (3,) f32   D of equation (2), unit length (luminance-weighted; for glossy
                                 records weighted by the glossy lobe too, see cache)
irradiance            (3,) f32   E_B = integral of L_i cos (RGB), indirect light only
gradient              (3,3) f32  dE/dx: rows RGB, columns world x, y, z (Ward & Heckbert's
                                 translational gradient, the paper's equation (6) made exact
                                 for the cosine-weighted cells)
caustic               (3,) f32   irradiance reached through mirrors/glass only (Lcaust)
glossy_magnitude      (3,) f32   M of equation (3) for the glossy lobe (0 for diffuse records)
wall                  (4,) f32   plane (n, n.P) of the nearest surface the gather hit, n facing B:
                                 a record is never used behind that plane (thin walls)
d_avg                 f32        harmonic mean distance to the surfaces the gather saw
radius                f32        validity radius: min(d_avg, nearest gather hit, curvature limit)
curvature             f32        |dn/dx| of the surface at B (from the triangle's corner normals)
material              i32        material index (glossy records serve only their material)
created               i32        frame (or render) number of creation
uses                  i32        how many lookups used the record
change_rate           f32        |grad E| / E in luminance (the irradiance-change criterion's rate,
                                 derived once at insertion: lookups then need neither field)
====================  =========  ====================================================

That is 164 bytes a record (``BYTES_PER_RECORD``).
"""
from __future__ import annotations

import numpy as np

FIELDS = {
    "position": ((3,), np.float32),
    "normal": ((3,), np.float32),
    "sigma": ((3,), np.float32),
    "light_vector": ((3,), np.float32),
    "irradiance": ((3,), np.float32),
    "gradient": ((3, 3), np.float32),
    "caustic": ((3,), np.float32),
    "glossy_magnitude": ((3,), np.float32),
    "wall": ((4,), np.float32),
    "d_avg": ((), np.float32),
    "radius": ((), np.float32),
    "curvature": ((), np.float32),
    "material": ((), np.int32),
    "created": ((), np.int32),
    "uses": ((), np.int32),
    "change_rate": ((), np.float32),
}
BYTES_PER_RECORD = sum(int(np.prod(shape, dtype=np.int64)) * np.dtype(dt).itemsize for shape, dt in FIELDS.values())


class Records:
    """A growable struct of arrays; ``records.position[:len(records)]`` etc."""

    def __init__(self, capacity=1024):
        self._n = 0
        self._cap = 0
        for name, (shape, dt) in FIELDS.items():
            setattr(self, "_" + name, np.zeros((0,) + shape, dt))
        self._grow(capacity)

    def __len__(self):
        return self._n

    def _grow(self, need):
        cap = max(need, 2 * self._cap, 1024)
        for name, (shape, dt) in FIELDS.items():
            old = getattr(self, "_" + name)
            new = np.zeros((cap,) + shape, dt)
            new[:self._n] = old[:self._n]
            setattr(self, "_" + name, new)
        self._cap = cap

    def __getattr__(self, name):
        if name in FIELDS:
            return getattr(self, "_" + name)[:self._n]
        raise AttributeError(name)

    def append(self, **fields):
        """Append k records given as arrays (missing fields are zero); returns their ids."""
        k = len(next(iter(fields.values())))
        if self._n + k > self._cap:
            self._grow(self._n + k)
        for name, value in fields.items():
            getattr(self, "_" + name)[self._n:self._n + k] = value
        ids = np.arange(self._n, self._n + k)
        self._n += k
        return ids

    def clear(self):
        for name in FIELDS:
            getattr(self, "_" + name)[:self._n] = 0
        self._n = 0

    @property
    def nbytes(self):
        return self._n * BYTES_PER_RECORD
