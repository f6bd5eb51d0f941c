"""The records store of the ILV cache: the records and both halves of the 5D structure (paper
sections 3 and 3.2).

* ``records``: every record's fields (``records.Records``, one array per field).
* ``spatial``: the validity sphere of every record (``spatial.SpatialIndex``), searched by the
  diffuse lookup (for diffuse surfaces the directional half collapses, section 4.2.2).
* ``glossy``: the records on view-dependent (glossy) surfaces filed again by direction, under
  the icosahedron's leaf faces (``icosahedron.GlossyIndex``).

Records are only appended; ``forget`` drops records from both indexes (a scene edit reached
them) and leaves their rows with radius 0. ``lock`` guards every change: the viewport's shading
threads and its records thread insert side by side, and a lookup takes a snapshot of the
spatial index under it and then searches without it.
"""
from __future__ import annotations

import threading

import numpy as np

from .clamping import neighbour_clamp
from .icosahedron import GlossyIndex
from .records import Records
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

    def __len__(self):
        return len(self.records)

    def insert(self, fields, glossy, clamp_floor=None):
        """Append records (``fields``: arrays by ``records.FIELDS`` name, ``change_rate`` included)
        and enter them in the indexes, the ones where ``glossy`` also by direction. Returns their ids.

        ``clamp_floor`` (a world radius; None: off): neighbour clamping (``clamping``) of the new
        records' radii and their neighbours', never below that radius."""
        with self.lock:
            if clamp_floor is not None:
                radius, shrink, shrunk = neighbour_clamp(self.spatial, self.records, fields["position"],
                                                         fields["radius"], clamp_floor)
                fields = dict(fields, radius=radius)
                self.records.radius[shrink] = shrunk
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
            self.forgotten += len(ids)

    @property
    def bytes_per_record(self):
        return self.records.nbytes // max(len(self.records), 1)

    def summary(self):
        """The store's figures for ``ILVCache.summary``."""
        return {"records": len(self.records), "bytes_per_record": self.bytes_per_record,
                "icosahedron_faces": self.glossy.ico.face_count}
