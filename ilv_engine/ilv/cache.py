"""The 5D indirect light vector cache (paper sections 2.1.2, 3 and 4.2-4.4): one scene's records
behind the calls the integrator, the F12 render and the viewport session make.

``ILVCache`` composes the parts, each in its own module:

* ``store``: the records and both halves of the 5D structure (positions: ``spatial``;
  directions of glossy records: the icosahedron's filing, ``icosahedron``), the lock, ``forget``;
* ``records``: a record's computation, the hemisphere gather of equation (5) in, its fields out
  (E, gradient, D, M, d_avg, wall plane, radius);
* ``lookup``: the validity criteria and weights of section 4.2 (``criteria``) and the
  interpolation of equations (2)-(3);
* ``cover``: where new records go (rounds, the seed, deferred records, the record budget).

The cache owns its identity: ``key`` (``key_for``) digests the scene without its camera and
every setting its records depend on, so a render with other settings makes a new cache.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..scene import fingerprint
from . import cover, lookup as interpolation, records as record_fields
from .criteria import Criteria
from .lookup import Lookup
from .store import RecordStore


@dataclass
class ILVSettings:
    gather_m: int = 32             # zenith cells of a record's gather (eq. 5)
    gather_n: int = 64             # azimuth cells
    radius_scale: float = 1.0      # validity radius = radius_scale * d_avg (bounded, see records)
    min_radius: float = 0.002      # as a fraction of the scene's bounding-box diagonal
    max_radius: float = 0.25       # as a fraction of the scene's bounding-box diagonal
    min_radius_pixels: float = 4.0  # the radius is at least this many pixels of the current camera
    max_radius_pixels: float = 96.0  # ... and at most this many (limits the size of blotches)
    split_threshold: int = 64      # records per icosahedron face before it splits into 4
    seed_fraction: float = 0.005   # records at this share of random pixels before an image (section 2.1.2)
    round_fraction: float = 0.02   # share of the uncovered points that become records in a late round
    max_rounds: int = 40
    # Early rounds spread new records out: at most one per cell of a world grid whose cell size
    # starts at stratify_start * max_radius * diagonal and halves every round down to the smallest
    # radius (then rounds take round_fraction of what is left). Records placed at random without
    # this pile up: a round of 2 % of 262,144 pixels made records that overlapped 30-fold.
    stratify_start: float = 0.5
    use_gradient: bool = True      # extrapolate each record's irradiance with its gradient
    criteria: Criteria = field(default_factory=Criteria)
    # Mitigations of the irradiance cache's failures (issue 16; each measured on and off by
    # ``bench --parts stability``, the README's "Where it fails" says what each fixes and costs):
    neighbour_clamping: bool = False   # Krivanek et al. 2006: r_i <= r_j + |x_i - x_j| between neighbours
    clamp_extrapolation: bool = False  # gradient-extrapolated E kept within the valid records' own E
    leak_guard: bool = True            # an occlusion ray between query point and record: hidden records count 0
    refresh_age: int = 0               # viewport, still view: records this many frames old are gathered again (0: off)
    refresh_per_frame: int = 32        # ... at most this many a frame


# Render settings a cache's records do not depend on: the work's split, the seed (it picks the
# noise; records made under another seed are as good an estimate) and the render cache's priority. Every other render setting and
# every ILV setting can change a record, where the records go, or which records a lookup accepts,
# so a change of any of them starts a new cache: the next F12 gives what a fresh process gives.
_NOT_IN_RECORDS = ("threads", "max_rays_per_batch", "seed", "priority_edges", "priority_change", "denoise")
# ... and its ILV-settings counterpart: the viewport's record refresh changes records made already,
# not what a new record is or which records a lookup accepts (an F12's records stay for a toggle)
_ILV_NOT_IN_RECORDS = ("refresh_age", "refresh_per_frame")


class ILVCache:
    """Records + 5D structure + validity criteria for one scene (geometry, lights, materials)."""

    def __init__(self, ctx, rt_settings, settings: ILVSettings | None = None, key=None):
        self.ctx = ctx
        self.rt = rt_settings
        self.settings = settings or ILVSettings()
        self.key = key or self.key_for(ctx.scene, rt_settings, self.settings)
        bounds = ctx.scene.bounds()
        lo, hi = (np.zeros(3), np.ones(3)) if bounds is None else bounds
        self.diagonal = float(max(np.linalg.norm(np.asarray(hi) - np.asarray(lo)), 1e-6))
        self.origin = np.asarray(lo, np.float64) - 0.01 * self.diagonal
        self.store = RecordStore(self.diagonal, self.origin, self.settings.criteria.s_dir,
                                 self.settings.split_threshold)
        self.camera = None
        self.frame = 0
        self.stats = {"records_created": 0, "records_reused": 0, "lookups": 0, "weight_sum": 0.0,
                      "gather_rays": 0, "records_dropped": 0}

    # -- identity ------------------------------------------------------------------------
    @staticmethod
    def key_for(scene, rt_settings, ilv_settings):
        """What a cache's records depend on: the scene without its camera, and the settings."""
        rt = tuple((k, v) for k, v in sorted(rt_settings.as_dict().items()) if k not in _NOT_IN_RECORDS)
        ilv = replace(ilv_settings, **{f.name: f.default for f in fields(ILVSettings) if f.name in _ILV_NOT_IN_RECORDS})
        return fingerprint(scene, rt, repr(ilv))

    @classmethod
    def reuse_or_new(cls, cache, ctx, rt_settings, settings: ILVSettings):
        """``cache`` rebound to ``ctx`` if its key is this scene's and these settings', else a new cache."""
        key = cls.key_for(ctx.scene, rt_settings, settings)
        if cache is None or cache.key != key:
            return cls(ctx, rt_settings, settings, key=key)
        cache.settings = settings  # (equal but for ``_ILV_NOT_IN_RECORDS``)
        cache.rebind(ctx, rt_settings, key)
        return cache

    def rebind(self, ctx, rt_settings, key=None):
        """Use the records with a new render context (the same scene, or an edit of it whose
        reach ``forget`` dropped); the key becomes the new scene's."""
        self.ctx, self.rt = ctx, rt_settings
        self.key = key or self.key_for(ctx.scene, rt_settings, self.settings)

    # -- the store -----------------------------------------------------------------------
    records = property(lambda self: self.store.records)
    spatial = property(lambda self: self.store.spatial)
    ico = property(lambda self: self.store.glossy.ico)
    lock = property(lambda self: self.store.lock)
    forgotten = property(lambda self: self.store.forgotten)

    def __len__(self):
        return len(self.store)

    def clear(self):
        self.store.clear()

    def forget(self, ids):
        """See ``RecordStore.forget``."""
        self.store.forget(ids)

    def insert(self, fields):
        """Store records given as arrays of ``records.FIELDS`` (missing fields are zero; ``change_rate``
        is derived). Returns their ids. Records with a field that is not finite cover nothing: they
        are left out and counted (``stats["records_dropped"]``)."""
        fields = record_fields.with_change_rate(fields)
        ok = record_fields.finite_rows(fields)
        if ok is not None and not ok.all():
            with self.lock:
                self.stats["records_dropped"] += int((~ok).sum())
            if not ok.any():
                return np.zeros(0, np.int64)
            fields = {name: np.asarray(value)[ok] for name, value in fields.items()}
        floor = self.settings.min_radius * self.diagonal if self.settings.neighbour_clamping else None
        return self.store.insert(fields, self.ctx.materials.spec_on[fields["material"]], floor)

    # -- record creation (``records``) ---------------------------------------------------
    def set_camera(self, camera):
        """The camera whose pixels bound the records' radii (section 4.2.1's radius in screen space)."""
        self.camera = camera

    def create(self, s, rng, cancel=None, camera=None):
        """Compute records at shading points ``s`` (seen from s.wo) and store them. Returns their ids.
        ``camera`` bounds their radii in pixels (default: ``set_camera``'s)."""
        n = len(s.p)
        if n == 0:
            return np.zeros(0, np.int64)
        camera = self.camera if camera is None else camera
        direct = record_fields.pixel_footprint(camera, s.p)
        footprint = direct if s.footprint is None else record_fields.pixel_footprint(camera, s.p, s.footprint)
        fields = record_fields.compute(self.ctx, self.rt, self.settings, s, rng, cancel, footprint,
                                       self.diagonal, self.frame, direct)
        ids = self.insert(fields)
        with self.lock:
            self.stats["records_created"] += n
            self.stats["gather_rays"] += n * self.settings.gather_m * self.settings.gather_n
        return ids

    # -- lookups (``lookup``, section 4.2) -----------------------------------------------
    def lookup(self, s) -> Lookup:
        return interpolation.lookup(self.store, self.ctx.materials, self.settings, s, self.ctx.tracer,
                                    self.rt.max_bounces)

    def covered(self, s, look: Lookup):
        return interpolation.covered(self.ctx.materials, self.settings.criteria, s, look)

    def radiance(self, s, look: Lookup):
        """(Lind, Lcaust) at shading points from their lookups."""
        return interpolation.radiance(self.ctx.materials, s, look)

    # -- coverage (``cover``, figure 2) --------------------------------------------------
    def indirect(self, s, sample, rng, cancel=None, policy=None):
        """(Lind, Lcaust, W) for shading points, creating records where too few are valid (figure 2)
        as far as ``policy`` (a ``cover.RecordPolicy``: the frame's budget or deferral; None: no
        limit) allows. The integrator's ``indirect`` callback (``sample`` is unused)."""
        return cover.indirect(self, s, rng, cancel, policy)

    def create_deferred(self, pending, rng, camera=None, budget=None, cancel=None, stop=None, batch=None):
        """See ``cover.create_deferred``."""
        return cover.create_deferred(self, pending, rng, camera, budget, cancel, stop, batch)

    def seed(self, camera, fraction, rng, cancel=None):
        """See ``cover.seed`` (section 2.1.2)."""
        cover.seed(self, camera, fraction, rng, cancel)

    def summary(self):
        st = dict(self.stats)
        st.update(self.store.summary())
        st["mean_weight"] = st["weight_sum"] / max(st["lookups"], 1)
        return st
