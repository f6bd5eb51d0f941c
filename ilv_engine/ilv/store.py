"""The records store of the ILV cache: the records and both halves of the 5D structure (paper
sections 3 and 3.2).

* ``records``: every record's fields (``records.Records``, one array per field).
* ``spatial``: the validity sphere of every record (``spatial.SpatialIndex``), searched by the
  diffuse lookup (for diffuse surfaces the directional half collapses, section 4.2.2).
* ``glossy``: the records on view-dependent (glossy) surfaces filed again by direction, under
  the icosahedron's leaf faces (``icosahedron.GlossyIndex``).

Records are appended, never moved or removed; ``forget`` drops records from both indexes (a
scene edit reached them) and leaves their rows with radius 0. Two changes write fields of stored
records in place: neighbour clamping (``insert``) shrinks radii, and a refresh (``refresh``)
rewrites E, its gradient, Ec, M and D as running means (and may shrink the radius). Both are safe
for a lookup that runs on an older snapshot of the index: a radius only shrinks (the index's
spheres stay supersets and every weight reads the current radius), and a refreshed record's
fields are one estimate of the same quantity or another, each a valid record (a lookup running
beside it may mix a record's old and new channels, for one frame).

``lock`` guards every change: the viewport's shading threads and its records thread insert side
by side, and a lookup takes a snapshot of the spatial index under it and then searches without
it. Neighbour clamping runs outside the lock too, on a snapshot of the index and of the records'
count, and is done again under the lock only when the store changed in between.
"""
from __future__ import annotations

import threading

import numpy as np

from .clamping import neighbour_clamp
from .icosahedron import GlossyIndex
from .records import BUDGET_BOUNCES, Records
from .spatial import SpatialIndex


class RecordStore:
    """Records + spatial index + icosahedron filing of one scene; see the module docstring."""

    def __init__(self, diagonal, origin, s_dir, split_threshold):
        self.diagonal = float(diagonal)
        self.origin = np.asarray(origin, np.float64)
        self.s_dir, self.split_threshold = s_dir, split_threshold
        self.lock = threading.RLock()
        self.clear()

    def clear(self):
        """Forget every record."""
        with self.lock:
            self.records = Records()
            self.spatial = SpatialIndex(self.diagonal / 4096, self.origin)
            self.glossy = GlossyIndex(self.s_dir, self.split_threshold, self.diagonal / 4096, self.origin)
            self.forgotten = 0  # records dropped by scene edits (``forget``)
            self.version = getattr(self, "version", 0) + 1  # counts inserts, forgets and clears

    def __len__(self):
        return len(self.records)

    def insert(self, fields, glossy, clamp_floor=None):
        """Append records (``fields``: arrays by ``records.FIELDS`` name, ``change_rate`` included)
        and enter them in the indexes, the ones where ``glossy`` also by direction. Returns their ids.

        ``clamp_floor`` (a world radius; None: off): neighbour clamping (``clamping``) of the new
        records' radii and their neighbours', never below that radius. A record's ``reach`` (absent:
        its radius) never exceeds its radius."""
        fields = dict(fields, reach=np.minimum(fields.get("reach", fields["radius"]), fields["radius"]))
        if "budget" not in fields:  # (no bounce-limit profile given: every share is the whole)
            fields["budget"] = np.full((len(fields["radius"]), BUDGET_BOUNCES), 255, np.uint8)
        clamp = None
        if clamp_floor is not None:  # outside the lock, on a snapshot (see the module docstring)
            with self.lock:
                seen = self.version
                spatial, n = self.spatial.snapshot(), len(self.records)
                rec = self.records
                position, radius = rec.position[:n], rec.radius[:n]
            clamp = neighbour_clamp(spatial, position, radius, fields["position"], fields["radius"], clamp_floor)
        with self.lock:
            if clamp is not None:
                if self.version != seen:  # records came or went meanwhile: clamp again, here
                    rec = self.records
                    clamp = neighbour_clamp(self.spatial.snapshot(), rec.position, rec.radius, fields["position"],
                                            fields["radius"], clamp_floor)
                radius, shrink, shrunk = clamp
                fields = dict(fields, radius=radius, reach=np.minimum(fields["reach"], radius))
                self.records.radius[shrink] = np.minimum(self.records.radius[shrink], shrunk)
                self.records.reach[shrink] = np.minimum(self.records.reach[shrink], self.records.radius[shrink])
            self.version += 1
            ids = self.records.append(**fields)
            self.spatial.insert(ids, fields["position"], fields["radius"])
            if glossy.any():
                rec = self.records
                self.glossy.file(ids[glossy], rec.sigma, rec.position, rec.radius)
            return ids

    def forget(self, ids):
        """Drop records ``ids`` from the lookups (a scene edit reached them, see ``edits``). Their
        rows stay in the store with radius 0; ``forgotten`` counts them."""
        ids = np.unique(np.asarray(ids, np.int64))
        if len(ids) == 0:
            return
        with self.lock:
            self.spatial.remove(ids)
            self.glossy.forget(ids)
            self.records.radius[ids] = 0.0
            self.records.reach[ids] = 0.0
            self.forgotten += len(ids)
            self.version += 1

    @property
    def bytes_per_record(self):
        return self.records.nbytes // max(len(self.records), 1)

    def summary(self):
        """The store's figures for ``ILVCache.summary``."""
        return {"records": len(self.records), "bytes_per_record": self.bytes_per_record,
                "icosahedron_faces": self.glossy.ico.face_count}
