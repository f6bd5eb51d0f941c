"""What every piece of the RT integrator shares: the per-scene context, the pass names of eq. (4), cancellation.

Every module of ``integrator/`` imports from here (and from ``..surface``), never from one another's
siblings above it in the chain render -> camera_paths -> gather -> paths -> nee, so the split makes
no import circle.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from ..lights import LightSet
from ..materials import MaterialTable
from ..sampling import normalize
from ..tracer import Tracer

# component of eq. (4) -> render pass name (Blender 5.0's standard names where the meaning coincides;
# compat.pass_name gives 4.x's short names)
PASSES = {
    "emission": "Emission",                   # Le seen directly (surfaces and lights)
    "environment": "Environment",             # background seen directly
    "direct": "Diffuse Direct",               # Ldir at shading points seen directly
    "indirect": "Diffuse Indirect",           # Lind at shading points seen directly
    "caustics": "Caustics",                   # Lcaust at shading points seen directly (no Blender equivalent)
    "specular": "Glossy Indirect",            # everything seen through a first mirror/glass reflection (Lspec)
    "transmission": "Transmission Indirect",  # everything seen through a first refraction (Lspec)
}
COMPONENTS = tuple(PASSES)


class Cancelled(Exception):
    """Raised inside the integrator when the caller asked to stop."""


class SampleGuard:
    """Where radiance is accumulated (pixels, paths, gathers), a sample that is not finite (NaN or
    infinite: a light or an emission beyond what float32 holds, 0 x inf) is left out, counted in
    ``dropped`` and said once in ``messages``; finite samples pass untouched. Shared by a render's
    threads."""

    MESSAGE = ("some samples of radiance were not finite (NaN or infinite: a light or an emission too "
               "strong for float32?) and were left out")

    def __init__(self):
        self.dropped = 0
        self.messages = []
        self._lock = threading.Lock()

    def clean(self, values):
        """``values`` (n, 3), with the rows that are not finite set to 0 (``values`` itself when all are)."""
        if len(values) == 0:
            return values
        with np.errstate(over="ignore", invalid="ignore"):
            total = values[:, 0] + values[:, 1] + values[:, 2]  # NaN or inf where any channel is
        ok = np.isfinite(total)
        if ok.all():
            return values
        keep = ok | np.isfinite(values).all(axis=1)  # a finite row whose sum overflowed stays
        values = np.where(keep[:, None], values, np.zeros((), values.dtype))
        with self._lock:
            self.dropped += int((~keep).sum())
            if self.MESSAGE not in self.messages:
                self.messages.append(self.MESSAGE)
        return values


def finite_samples(ctx, values):
    """``values`` through ``ctx.guard`` (:class:`SampleGuard`), or a guard of its own for a context without one."""
    guard = getattr(ctx, "guard", None)
    return (guard if guard is not None else SampleGuard()).clean(values)


@dataclass
class RenderContext:
    """Everything built once per scene and shared by every render of it."""

    scene: object
    tracer: Tracer
    materials: MaterialTable
    lights: LightSet
    tri_ng: np.ndarray          # (T, 3) unit geometric normals as stored
    # per-point BSDF rows and the alpha test (``textures.shading.Shading``); None for a scene of
    # constant, opaque materials (the paper's scenes): then nothing of it runs
    shading: object = None
    guard: SampleGuard = field(default_factory=SampleGuard)  # non-finite samples left out (counted)
    # the caustic cache (``caustics.CausticCache``) of the settings ``caustics_for`` last built it for;
    # ``caustics_carried``: it is another context's (``carry_caustics``) until ``rebuild_caustics`` ends
    caustics: object = None
    _caustics_key: tuple = None
    _caustics_lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)
    caustics_carried: bool = False

    @staticmethod
    def build(scene, tracer_threads=1):
        """``tracer_threads`` splits each ray batch; the F12 renderer already runs two tiles at once."""
        mt = MaterialTable.build(scene.materials)
        tris = scene.triangles.astype(np.float32)
        if len(tris):
            ng = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
            ng = normalize(ng).astype(np.float32)
        else:
            ng = np.zeros((0, 3), np.float32)
        shading = None
        if scene.material_graphs or (mt.opacity < 1).any():
            from ..textures.shading import Shading  # noqa: PLC0415

            shading = Shading.build(scene, mt)
        alpha = shading is not None and shading.has_cutouts
        tracer = Tracer(tris, threads=tracer_threads, opacity=shading.opacity if alpha else None,
                        cutout=shading.cutout if alpha else None)
        return RenderContext(scene, tracer, mt, LightSet(scene, mt), ng, shading)

    def caustics_for(self, st):
        """The caustic cache for the settings ``st`` (built on the first call, kept while the photon
        count and the bounce limits stay; None where ``st.caustic_photons`` is 0 or the scene has no
        mirrors or glass for a light to shine through). Every thread of a render gets the same one."""
        count = int(getattr(st, "caustic_photons", 0))
        key = (count, st.max_bounces, st.glossy_bounces, st.transmission_bounces, st.seed)
        if key == self._caustics_key:
            return self.caustics
        with self._caustics_lock:
            if key != self._caustics_key:
                self.caustics_carried = False
                from ..caustics import CausticCache  # noqa: PLC0415

                cache = None
                if count > 0 and CausticCache.needed(self):
                    cache = CausticCache(self, st, seed=st.seed)
                    cache.refine(count)
                self.caustics, self._caustics_key = cache, key
        return self.caustics

    def carry_caustics(self, old):
        """Take the caustic cache of ``old`` (the context this one replaces after an object edit: the
        same material rows, lights and world) as this one's until ``rebuild_caustics`` has shot this
        scene's photons, so that no frame waits for them (a pass of 262,144 photons takes seconds, and
        dragging an object re-exports the scene on every update). Its caustics are those of the scene
        before the edit meanwhile. Returns whether there was one to carry."""
        with old._caustics_lock:
            cache, key = old.caustics, old._caustics_key
        if cache is None:
            return False
        with self._caustics_lock:
            self.caustics, self._caustics_key, self.caustics_carried = cache, key, True
        return True

    def rebuild_caustics(self):
        """The carried cache (``carry_caustics``) replaced by one of this scene's own photons, shot now
        with the carried one's settings (None where the scene has nothing left to cache). Nothing
        changes where the settings changed meanwhile (``caustics_for`` built its own). Returns
        whether it replaced the carried cache."""
        with self._caustics_lock:
            carried, key = self.caustics, self._caustics_key
            if not self.caustics_carried:
                return False
        from ..caustics import CausticCache  # noqa: PLC0415

        st = carried.st
        cache = None
        if CausticCache.needed(self):
            cache = CausticCache(self, st, seed=st.seed)
            cache.refine(key[0])
        with self._caustics_lock:
            if not (self.caustics_carried and self._caustics_key == key and self.caustics is carried):
                return False
            self.caustics, self.caustics_carried = cache, False
        return True

    def render_messages(self):
        """What renders of this context met that the user should hear of, once each: the
        materials' (unsupported nodes, missing images: ``Shading.messages``) and the sample guard's,
        with its count. F12 and the command line report them after the render."""
        out = list(self.shading.messages) if self.shading is not None else []
        if self.guard.dropped:
            out.append(f"{self.guard.MESSAGE} ({self.guard.dropped} samples)")
        return out


def check_cancel(cancel):
    """Raise :class:`Cancelled` when ``cancel()`` says so."""
    if cancel is not None and cancel():
        raise Cancelled()
