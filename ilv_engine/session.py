"""The viewport session: scene, tracer, ILV cache and render cache behind one ``step(camera)``.

A plain Python object (tests and the ``orbit`` command create it without Blender's
window). Each ``step`` takes a camera and a budget and returns the next image:

* ``rt``:  the paper's ray tracer re-renders every pixel every frame;
* ``rc``:  the render cache over RT samples: reproject the last frame's points,
  fill holes, recompute only the pixels chosen by priority + error diffusion;
* ``ilv``: the same render cache, the samples shaded with the 5D ILV cache.

Every frame's samples are averaged into the points their pixels show where those lie on the
sample's surface (``PointCache.accumulate``: a running mean and variance, still camera or
moving), so what stays in view keeps converging during an orbit, and while the camera stays the
image converges to the F12 image of that view; a still view also (``ILVSettings.refresh_age``)
gathers its old ILV records again (``ilv/refresh.py``). Every pixel's primary ray is traced each
frame (``gbuffer.primary_gbuffer``, once for a still view): a reprojected point is shown only
where it lies on the surface its pixel shows (``gbuffer.keep_visible``), holes are filled from
their own surface only (``holes.fill_holes``), and the ones no point of it reaches get the frame's
samples first. The image shown is filtered with the scene's pixel filter, each pixel's
value where its point lies in it (``render_cache/reconstruction``).
"""
from __future__ import annotations

import dataclasses
import functools
import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from . import heap
from .camera import inverse4, view_problem
from .ilv import ILVCache, ILVSettings, RecordPolicy
from .ilv.refresh import ViewRefresh
from .integrator import RenderContext, render_image, shade_pixels
from .render_cache.fireflies import clamp_fireflies
from .render_cache.gbuffer import background_radiance, keep_visible, primary_gbuffer
from .render_cache.holes import fill_holes
from .render_cache.points import PointCache, relative_change
from .render_cache.priority import choose_samples, priority_image, specular_priority
from .render_cache.reconstruction import pixel_filter, range_guide, sparse_reach, surface_fill, surface_filter
from .render_cache.reproject import reproject
from .render_cache.samples import SHADE_CHUNK, occluded, sample_count, shade_samples, store_samples, unfilled_first
from .settings import RenderSettings

log = logging.getLogger("ilv_preview")

METHODS = ("rt", "rc", "ilv")
# a pixel's shading cost is measured on frames of at least this many samples (a few samples cost
# mostly the frame's fixed shading work, its records among them: measured 1.5 ms a sample for 16
# at 512 x 512, against 22 us in the first picture, which then kept the next frames at 16 samples)
RATE_MIN_SAMPLES = 256
SPARSE_FRAME = 0.3   # share of pixels without a point above which holes are filled after shading
# settings a change of which takes effect on the next frame, every point and record kept: the render
# cache's priority (RenderSettings) and the record refresh (ILVSettings); neither changes a sample
NEXT_FRAME = ("priority_edges", "priority_change", "denoise")
NEXT_FRAME_ILV = ("refresh_age", "refresh_per_frame")


@dataclass
class FrameResult:
    image: np.ndarray                  # (H, W, 3) float32 linear radiance
    stats: dict = field(default_factory=dict)


DEFER_RECORDS = True  # see _render_cache_step
# records a call of the records thread makes at most: a stop waits for one such call at most
# (about 3 ms a record at 32 x 64 gather cells on this machine)
DEFER_BATCH = 4


def _same_camera(a, b):
    return (a is not None and b is not None and a.width == b.width and a.height == b.height
            and np.array_equal(a.view_matrix, b.view_matrix)
            and np.array_equal(a.projection_matrix, b.projection_matrix))


class ViewportSession:
    def __init__(self, scene, settings: RenderSettings | None = None, method="ilv",
                 ilv_settings: ILVSettings | None = None, fraction=0.08, budget_ms=None, seed=None,
                 progressive=False, records_per_frame=None):
        settings = settings or RenderSettings()
        self._apply_settings(settings if seed is None else settings.with_(seed=seed), method, ilv_settings)
        self.fraction = fraction
        self.budget_ms = budget_ms
        # progressive (the viewport): the first picture, too, is only the frame's budget of pixels
        # (holes filled), and at most records_per_frame ILV records are made a frame; without it
        # (the orbit command, the paper's Table 1) the first picture computes every pixel.
        self.progressive = bool(progressive)
        self.records_per_frame = records_per_frame
        self.rng = np.random.default_rng([self.settings.seed, 11])
        self.frame_index = 0
        self.view_id = 0       # changes whenever the camera does
        self._camera = None
        self._sec_per_pixel = None
        self._last_shade_s = 0.0
        self._overhead_s = 0.0  # the last frame's time outside shading (reprojection, priority ...)
        self._refresh_s = 0.0   # ... and outside the record refresh (``_refresh_records``)
        self._t_frame = 0.0     # when the frame being made began
        self._accumulated = 0   # the last frame's samples that a point took (``points.accumulate``)
        self._fireflies = 0     # the last frame's pixels shown clamped (``render_cache.fireflies``)
        self.points = None
        self._edits = []  # (new boxes, first view after the edit) of recent object edits (update_scene)
        self.display_filter = True  # filter the shown image with the pixel filter (reconstruction.py)
        self.surface_filter = True  # spread the pixels of few samples over their surface (reconstruction.py)
        self.range_term = True  # ... less across a luminance step beyond the samples' noise (range_guide)
        self.firefly_clamp = True  # pixels of few samples shown at most a few times their neighbours' (fireflies.py)
        self._pool = ThreadPoolExecutor(max_workers=self._threads, thread_name_prefix="ilv-shade")
        # the ILV records a moving frame leaves to later are made here while the next frame is
        # prepared and shaded (``_render_cache_step``)
        self._records_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="ilv-records")
        self._records_jobs = []  # its work not yet joined, oldest first
        self._records_stop = threading.Event()  # ends the newest job (the older ones have theirs set)
        self._refresh = ViewRefresh()  # a still view's old records gathered again (``ilv/refresh``)
        # an object edit's photons are shot here while the frames go on (``_rebuild_caustics``)
        self._photon_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="ilv-photons")
        self._caustics_job = None
        self._still_frames = 0  # frames in a row of one camera after its first (``sample_count``)
        self.set_scene(scene)

    def _apply_settings(self, settings, method, ilv_settings):
        if method not in METHODS:
            raise ValueError(f"unknown method {method!r} (choose from {', '.join(METHODS)})")
        self.method = method
        self.settings = settings
        # one sample a pixel per frame. While the camera stays it has as many light samples as an
        # F12 pixel gets in all (its pixel samples x light samples), so that refinement converges
        # as fast as before; while it moves (``motion_settings``) those of one F12 pixel sample: a
        # whole pixel's (16 on Cornell Box 1) brought an orbit's last frame no closer to Cycles
        # (relMSE 0.0069-0.0082, against 0.0077-0.0079 with 4) and cost a sixth of the frame
        # (157 -> 133 ms)
        st = settings
        self.sample_settings = st.with_(pixel_samples=1,
                                        light_samples=max(1, st.light_samples * max(1, st.pixel_samples)))
        # each sample lands inside its own pixel (box filter), and its point is where that same ray
        # hit: a wider filter let a silhouette pixel's sample hit a wall while the pixel's centre saw
        # the background, and the wall's colour then sat on a background point, floating behind
        # the scene in later views
        self.sample_settings = self.sample_settings.with_(filter_type="BOX", filter_width=1.0)
        self.motion_settings = self.sample_settings.with_(light_samples=max(1, st.light_samples))
        self.ilv_settings = ilv_settings or ILVSettings()

    def configure(self, settings: RenderSettings, method=None, ilv_settings: ILVSettings | None = None):
        """New render settings (the viewport re-reads them on every update, as Cycles does).

        If anything differs, the next frame uses them: every cached point and ILV record is
        dropped (they were computed with the old settings), the ray tracer is kept; a change of
        only ``NEXT_FRAME`` / ``NEXT_FRAME_ILV`` settings keeps them (dragging Edge Priority does
        not restart the image). Returns whether anything changed."""
        method = method or self.method
        ilv_settings = ilv_settings or self.ilv_settings
        if (settings, method, ilv_settings) == (self.settings, self.method, self.ilv_settings):
            return False
        if method == self.method and _differ_only(settings, self.settings, NEXT_FRAME) \
                and _differ_only(ilv_settings, self.ilv_settings, NEXT_FRAME_ILV):
            self._apply_settings(settings, method, ilv_settings)
            if self.cache is not None:  # (its key leaves the refresh out: ``ILVCache.key_for``)
                self.cache.settings = self.ilv_settings
                self.cache.rebind(self.ctx, self.sample_settings)
            return True
        self._join_records()
        threads = self._threads
        self._apply_settings(settings, method, ilv_settings)
        if self._threads != threads:
            self._pool.shutdown(wait=True)
            self._pool = ThreadPoolExecutor(max_workers=self._threads, thread_name_prefix="ilv-shade")
        self.rng = np.random.default_rng([self.settings.seed, 11])
        self.frame_index = 0
        self._camera = None  # the next frame is a first picture, as in a fresh session
        self._sec_per_pixel = None  # a pixel's cost changes with the settings
        self._reset_caches()
        return True

    @property
    def _threads(self):
        return max(1, int(self.settings.threads))

    # -- scene changes -------------------------------------------------------------------
    def set_scene(self, scene):
        """A new scene model (geometry, materials, lights or world changed): every cache is rebuilt."""
        self._join_records()
        self.scene = scene
        b = scene.bounds()
        extent = 1.0 if b is None else max(float(np.max(np.asarray(b[1]) - np.asarray(b[0]))), 1.0)
        self._background_distance = 1e4 * extent  # where points of pixels that see the background sit
        self.ctx = RenderContext.build(scene, tracer_threads=1)
        self._reset_caches()

    def _reset_caches(self):
        """Drop every cached point and ILV record (the scene and its ray tracer stay)."""
        self._stats_mark = None  # the ILV cache's counters when the last frame ended (see step)
        self.cache = None
        self._refresh = ViewRefresh()  # (the old one joined: ``_join_records``)
        self.last_frame = self.last_priority = None
        self._gbuffer = None  # (camera, gbuffer.HoleSurface) of the last frame
        self._edits = []
        if self.method == "ilv":
            self.cache = ILVCache(self.ctx, self.sample_settings, self.ilv_settings)
        if self.points is not None:
            self.points.clear()

    def update_scene(self, scene):
        """A re-exported scene model. An edit of some objects keeps every cached point and ILV record
        it cannot reach (``edits``), and the caustic cache serves until the photon thread has shot the
        edited scene's (``_rebuild_caustics``); lights, world or material-table changes rebuild everything.
        Returns the :class:`edits.SceneEdit`."""
        from .edits import affected_points, affected_records, diff_scenes, hidden_from  # noqa: PLC0415

        self._join_records()
        edit = diff_scenes(self.scene, scene)
        if edit.full:
            self.set_scene(scene)
            return edit
        if edit.empty:
            self.scene = scene  # the same light transport (names, order or camera may differ)
            return edit
        self.scene = scene
        old_ctx, self.ctx = self.ctx, RenderContext.build(scene, tracer_threads=1)
        self._rebuild_caustics(old_ctx)
        b = scene.bounds()
        diagonal = 1.0 if b is None else float(max(np.linalg.norm(np.asarray(b[1]) - np.asarray(b[0])), 1e-6))
        P = self.points
        if P is not None:
            live = np.flatnonzero(P.alive)
            drop = affected_points(edit, P.position[live], P.normal[live], scene.lights, diagonal)
            cam = self._camera
            if cam is not None and len(edit.new_boxes):
                c2w = inverse4(cam.view_matrix)
                drop |= hidden_from(c2w[:3, 3], P.position[live], edit.new_boxes, cam.is_ortho, -c2w[:3, 2])
            P.alive[live[drop]] = False
            edit.points_dropped, edit.points_kept = int(drop.sum()), int(len(live) - drop.sum())
        if self.cache is not None:
            rec = self.cache.records
            drop = np.flatnonzero(affected_records(edit, rec.position, rec.normal, diagonal) & (rec.radius > 0))
            self.cache.rebind(self.ctx, self.sample_settings)
            self.cache.forget(drop)
            edit.records_dropped = int(len(drop))
        # older points behind the changed objects' new places get a ray test in the coming frames
        # (a view the edit was not made from may see them through where the object now is)
        self._edits = (self._edits + [(edit.new_boxes, self.view_id + 1)])[-8:]
        self.view_id += 1  # points from now on are "after the edit"
        self.last_frame = self.last_priority = None
        self._gbuffer = None  # (the geometry changed)
        return edit

    def _rebuild_caustics(self, old_ctx):
        """After an object edit: the caustic cache of ``old_ctx`` serves the frames while this scene's
        photons are shot on the photon thread (``RenderContext.carry_caustics``), so that no frame
        waits seconds for them, however often a drag re-exports the scene; a rebuild for an older
        edit that has not started is dropped. With one thread (``threads`` 1) the next frame shoots
        them, as it did before."""
        if self.settings.threads < 2 or not self.ctx.carry_caustics(old_ctx):
            return
        if self._caustics_job is not None:
            self._caustics_job.cancel()
        self._caustics_job = self._photon_pool.submit(self.ctx.rebuild_caustics)
        self._caustics_job.add_done_callback(_log_failure)

    def close(self):
        """Stop the shading threads (the session cannot step afterwards). An error of the records
        thread's last work is logged, not raised: closing always succeeds."""
        try:
            self._join_records()
        except Exception:  # noqa: BLE001
            log.exception("ILV Preview: the records thread failed")
        finally:
            self._pool.shutdown(wait=True)
            self._records_pool.shutdown(wait=True)
            # (a photon pass under way ends on its own: closing does not wait seconds for it)
            self._photon_pool.shutdown(wait=False, cancel_futures=True)

    def _join_records(self):
        """End the records thread's work on what moving frames left to later
        (``_render_cache_step``): it finishes the call it is in; the points it had no time for are
        sampled again (their W is 0); a record refresh ends after its batch. Re-raises what that
        work raised."""
        self._records_stop.set()
        jobs, self._records_jobs = self._records_jobs, []
        try:
            self._refresh.join()
        finally:
            for job in jobs:
                job.result()

    def _defer_records(self, pending, camera, budget):
        """Hand the points a moving frame filed to the records thread; the work the frame before
        handed it ends after its current call (the points of it still uncovered that this frame
        sampled again are in ``pending``)."""
        self._records_stop.set()
        for job in [j for j in self._records_jobs if j.done()]:
            self._records_jobs.remove(job)
            job.result()
        rng = np.random.default_rng(self.rng.integers(0, 2 ** 63))
        self._records_stop = threading.Event()
        self._records_jobs.append(self._records_pool.submit(
            self.cache.create_deferred, pending, rng, camera, budget, stop=self._records_stop, batch=DEFER_BATCH))

    def clear_caches(self):
        """Forget every cached point and ILV record (the scene and its ray tracer stay)."""
        self._join_records()
        self._reset_caches()

    def overlay(self, kind, image):
        """The overlay ``kind`` (see ``render_cache.overlays``) of the last frame."""
        from .render_cache.overlays import overlay_image  # noqa: PLC0415

        records = self.cache.records.position[:len(self.cache)] if self.cache is not None else None
        return overlay_image(kind, image, self.last_frame, self.last_priority, records, self._camera)

    # -- one frame ------------------------------------------------------------------------
    def step(self, camera, fraction=None, budget_ms=None):
        """The next image of ``camera``. A view that cannot be rendered (``camera.view_problem``: NaN,
        a zero scale, a singular projection, no pixels) gives a black frame whose stats' "message"
        says why; it changes no cache, and the next good view goes on from the last good one."""
        t0 = self._t_frame = time.perf_counter()
        problem = None if camera is self._camera else view_problem(camera)  # (a still view: checked once)
        if problem is not None:
            return self._black_frame(camera, problem, t0)
        fraction = self.fraction if fraction is None else fraction
        budget_ms = self.budget_ms if budget_ms is None else budget_ms
        # the counters from where the last frame ended: the records the records thread makes
        # between two frames count in the next one
        before = None if self.cache is None else (self._stats_mark or dict(self.cache.stats))
        if self.method == "rt":
            result = render_image(self.ctx, camera, self.settings.with_(seed=self.settings.seed + self.frame_index))
            image, pixels = result.combined, camera.width * camera.height
        else:
            image, pixels = self._render_cache_step(camera, fraction, budget_ms)
        if self._still_frames == 1:
            # the camera has stopped: what the moving frames freed in their threads' malloc arenas goes
            # back to the system (``heap``; 6-10 ms at 1280 x 800, once a stop)
            heap.trim()
        if self.method != "rt":
            self._overhead_s = max(time.perf_counter() - t0 - self._last_shade_s - self._refresh_s, 0.0)
        self._camera = camera
        self.frame_index += 1
        stats = {"ms": 1000 * (time.perf_counter() - t0), "pixels": int(pixels), "frame": self.frame_index - 1,
                 "pixel_share": float(pixels) / max(camera.width * camera.height, 1)}
        if self.method != "rt":
            stats["accumulated"] = self._accumulated  # samples averaged into a point (points.accumulate)
            stats["fireflies"] = self._fireflies  # pixels shown clamped (render_cache.fireflies)
        if self.cache is not None:
            after = dict(self.cache.stats)
            self._stats_mark = after
            stats["records_created"] = after["records_created"] - before["records_created"]
            stats["records_reused"] = after["records_reused"] - before["records_reused"]
            stats["records"] = len(self.cache)
        return FrameResult(image, stats)

    def _black_frame(self, camera, problem, t0):
        shape = (max(int(camera.height), 1), max(int(camera.width), 1), 3)
        stats = {"ms": 1000 * (time.perf_counter() - t0), "pixels": 0, "frame": self.frame_index,
                 "pixel_share": 0.0, "message": problem}
        if self.cache is not None:
            stats.update(records_created=0, records_reused=0, records=len(self.cache))
        return FrameResult(np.zeros(shape, np.float32), stats)

    def _render_cache_step(self, camera, fraction, budget_ms):
        H, W = camera.height, camera.width
        npx = H * W
        if self.points is None or self.points.capacity < npx:  # (the points kept across a resize)
            self.points = PointCache(2 * npx) if self.points is None else self.points.resized(2 * npx)
        still = _same_camera(camera, self._camera)
        self._still_frames = self._still_frames + 1 if still else 0
        if not still:
            self.view_id += 1
        if self.cache is not None:
            self.cache.set_camera(camera)
            self.cache.frame += 1  # the records' ``created`` counts viewport frames
        frame = reproject(self.points, camera, view=self.view_id, threads=self._threads)
        # the surface each pixel shows: points elsewhere are not shown (their pixels become holes)
        surface = self._primary(camera, still)
        self._hidden = keep_visible(frame, surface, self.points)
        self._prune_edits()
        # few points (a wide disocclusion, a scene edit, the first picture): the holes are filled
        # after this frame's samples are in, from them too; else now, from the points alone
        sparse = frame.empty.mean() > SPARSE_FRAME
        first = not (~frame.empty).any()
        if not first:
            # the priority image and the error diffusion read the frame's age, W, density and the
            # points' variance, the hole filling writes its colours: side by side
            count = self._sample_count(npx, fraction, budget_ms, self._still_frames)
            use_weight = self.cache is not None
            st = self.settings

            def prioritize():
                p = priority_image(frame, use_weight, still, st.priority_edges, st.priority_change, self.points,
                                   frame.variance)
                p = specular_priority(p, frame, self.points, still)
                return p, choose_samples(p, count, self.rng)

            prio = self._pool.submit(prioritize)
        if not sparse:
            frame = self._fill(frame, surface, camera)
        if first and not self.progressive:
            idx = np.arange(npx)  # the first picture: every pixel
            priority = np.ones((H, W), np.float32)
        elif first:
            priority = np.ones((H, W), np.float32)
            idx = choose_samples(priority, self._sample_count(npx, fraction, budget_ms), self.rng)
        else:
            priority, idx = prio.result()
            # holes no point of their surface reached get the samples first, and in a still view every
            # hole does (the view is complete before its points are refined)
            tiers = ([frame.empty] if still else []) + ([frame.unfilled] if frame.unfilled is not None else [])
            for holes in tiers:  # (the last tier's pixels come first)
                if holes.any():
                    priority = np.maximum(priority, holes.astype(np.float32))
                    idx = unfilled_first(idx, holes.ravel(), count, self.rng)
        self.last_frame, self.last_priority = frame, priority
        t_shade = time.perf_counter()
        budget = self.records_per_frame if self.progressive else None
        # While the camera moves (and two threads are allowed), the shading threads make no ILV
        # records: the points that need one are shaded as over a record budget (a small RT gather,
        # W = 0, so the next frames resample them first), their records are made a few at a time on
        # a third thread while the next frame is prepared and shaded, until the next moving frame
        # hands over its own points. A still camera makes its records at once (refinement converges
        # to the F12 image); one thread (``threads == 1``) keeps every step in order.
        defer = DEFER_RECORDS and self.cache is not None and not still and not first and self.settings.threads >= 2
        policy = RecordPolicy(budget, defer)
        smp = self._shade(camera, idx, still, policy)
        if policy.deferred:
            self._defer_records(policy.deferred, camera, budget)
        self._last_shade_s = time.perf_counter() - t_shade
        if len(idx):  # (fewer samples: only a lower cost, as after a first frame that compiled the kernels)
            rate = self._last_shade_s / len(idx)
            if len(idx) >= RATE_MIN_SAMPLES or self._sec_per_pixel is None or rate < self._sec_per_pixel:
                self._sec_per_pixel = rate
        self._refresh_records(still, budget_ms)
        image = frame.color
        slot = frame.point.ravel()[idx]
        change = relative_change(smp.radiance, image.reshape(-1, 3)[idx], slot >= 0)
        self.points.grow_older()  # every point ages a frame; the ones computed now start at 0
        frame.offset = np.ascontiguousarray(frame.offset, np.float32)  # (the shown points' places in their pixels)
        shown, where, self._accumulated = store_samples(self.points, camera, self.view_id, still, idx, slot, smp,
                                                        change, self.ctx.materials, self.ilv_settings.criteria.s_dir,
                                                        frame.offset, self._edits[-1][1] if self._edits else None)
        flat = image.reshape(-1, 3)
        flat[idx] = shown
        point = frame.point.ravel().copy()
        point[idx] = where  # the point each pixel shows now (the fill reads their surfaces)
        point = point.reshape(H, W)
        image = flat.reshape(H, W, 3)
        if sparse and len(idx) < npx:  # fill the holes from the points and this frame's samples
            both = dataclasses.replace(frame, color=image, point=point)
            if self.surface_filter:  # (the surface filter's reach fills them: ``_display``)
                world = self._world(camera, image, point < 0, surface)
                return self._display(image, frame.offset, surface, point, both, world), len(idx)
            image = self._fill(both, surface, camera).color
        return self._display(image, frame.offset, surface, point), len(idx)

    def _fill(self, frame, surface, camera):
        """``holes.fill_holes`` of ``frame``, each hole only from its own surface (``surface``: the frame's
        ``gbuffer.primary_gbuffer``); a background hole shows the world (``_world``)."""
        holes = frame.empty
        if not holes.any():
            return fill_holes(frame)
        world = self._world(camera, frame.color, holes, surface)  # (the frame's own colours: reproject's)
        return fill_holes(frame, dataclasses.replace(surface, mask=holes), self.points, world)

    def _world(self, camera, image, holes, surface):
        """The holes of ``holes`` whose pixel's ray met no surface (the G-buffer's background), set in
        ``image`` (H, W, 3), in place, to what that ray sees (``gbuffer.background_radiance``): exact,
        where a fill would blur the world between its samples. Returns them ((H, W) bool)."""
        world = holes & ~(surface.depth < np.inf)
        if world.any():
            image[world] = background_radiance(self.ctx, camera, world)
        return world

    def _primary(self, camera, still):
        """``gbuffer.primary_gbuffer`` of ``camera``, traced once for a still view."""
        if still and self._gbuffer is not None and _same_camera(self._gbuffer[0], camera):
            return self._gbuffer[1]
        surface = primary_gbuffer(self.ctx, camera, self.scene.object_index, self._threads)
        self._gbuffer = (camera, surface)
        return surface

    def _prune_edits(self):
        """Forget the recent edits no live point predates (``store_samples`` reads the newest)."""
        if not self._edits or self.points is None:
            return
        alive = self.points.alive
        oldest = int(self.points.view[alive].min()) if alive.any() else self.view_id
        self._edits = [e for e in self._edits if oldest < e[1]]

    def _refresh_records(self, still, budget_ms):
        """The records this still view used gathered again (``ilv/refresh``): on the records thread
        where moving frames defer records (it never lengthens a frame; a moving frame, new
        settings or a new scene stop it), else now, within what is left of ``budget_ms``. Its time
        counts neither as shading (``_sec_per_pixel``) nor as the frame's fixed work."""
        t = time.perf_counter()
        if self.cache is not None:
            pool = self._records_pool if DEFER_RECORDS and self.settings.threads >= 2 else None
            left = None if budget_ms is None or pool is not None else budget_ms / 1000.0 - (t - self._t_frame)
            self._refresh.after_frame(self.cache, self.view_id, still, self.rng, pool, left)
        self._refresh_s = time.perf_counter() - t

    def _display(self, image, offset=None, surface=None, point=None, holes=None, world=None):
        """The image shown (``reconstruction``): the fireflies among the pixels of few samples scaled
        down (``fireflies.clamp_fireflies``, the points unchanged), the pixels of few samples spread over
        their own surface (``surface_filter``, with the G-buffer ``surface`` and the samples of the points
        ``point`` shows;
        mirror and glass pixels too where the range term holds apart what they show, else kept), then
        the scene's pixel filter, each pixel's value taken where in
        it its point lies (``offset``, (H, W, 2)). ``holes``: the frame (its ``point`` that one) of a sparse
        frame whose holes are not filled yet: the filter fills them (``surface_fill``), the hole fill
        only those it does not reach; ``world``: its background holes, set already (``_world``)."""
        self._fireflies = 0
        if surface is not None and point is not None:
            P = self.points
            has = point >= 0
            slot = np.maximum(point, 0)
            count = np.where(has, P.samples[slot], 0)
            radius, sigma = sparse_reach(has.mean())
            if self.firefly_clamp:
                # a mirror or glass point of another view vouches for no neighbour: what it showed has
                # moved since (a patch of them, each one sample of an older view, vouched for each other)
                vouch = ~(has & P.delta[slot] & (P.view[slot] != self.view_id)) if P.delta.any() else None
                image, self._fireflies = clamp_fireflies(image, count, radius, vouch=vouch)
            if self.surface_filter:
                tone = None
                if self.range_term:
                    tone = range_guide(image, count, np.where(has, P.m2[slot], 0.0), surface.object, reach=radius)
                # mirror and glass pixels show what lies beyond them, not their surface's shading: without
                # a range term that holds their neighbours' other things apart, they are shown as they are
                ranged = tone is not None and np.isfinite(tone[..., 1]).any()
                keep = np.zeros_like(has) if ranged else has & P.delta[slot]
                if world is not None:
                    keep |= world
                if holes is None:
                    image = surface_filter(image, count, surface, keep, self._threads, radius=radius, sigma=sigma,
                                           tone=tone)
                else:
                    image, unreached = surface_fill(image, count, surface, keep, self._threads, radius=radius,
                                                    sigma=sigma, tone=tone)
                    if unreached.any():
                        rest = dataclasses.replace(holes, color=image)
                        image = fill_holes(rest, dataclasses.replace(surface, mask=~has), P, ~has & ~unreached).color
        if not self.display_filter:
            return image
        return pixel_filter(image, self.settings.filter_width, self.settings.filter_type, offset)

    def _occluded(self, camera, position, normal):
        """``render_cache.samples.occluded`` with this session's tracer (``reproject``'s ray test)."""
        return occluded(self.ctx, camera, position, normal)

    def _sample_count(self, npx, fraction, budget_ms, still_frames=0):
        # the budget covers the whole frame: what is left after the fixed work of the last one
        return sample_count(npx, fraction, budget_ms, self._sec_per_pixel, self._overhead_s, still_frames)

    def _shade(self, camera, idx, still=False, policy=None):
        """``render_cache.samples.shade_samples`` of the pixels ``idx``, with ``sample_settings``' light
        samples when the camera is ``still``, else ``motion_settings``'."""
        indirect = None if self.cache is None else functools.partial(self.cache.indirect, policy=policy)
        return shade_samples(self.ctx, self.sample_settings if still else self.motion_settings, camera, idx,
                             self.rng, indirect, self._pool, self._threads, self._background_distance,
                             self.scene.object_index, SHADE_CHUNK, shade_pixels)


def _log_failure(job):
    """A photon thread's job's error, logged (the carried caustic cache stays in use)."""
    if not job.cancelled() and job.exception() is not None:
        log.error("ILV Preview: the caustic photons of the edited scene failed: %s", job.exception(),
                  exc_info=job.exception())


def _differ_only(a, b, names):
    """Whether settings dataclasses ``a`` and ``b`` differ at most in the fields ``names``."""
    return dataclasses.replace(a, **{k: getattr(b, k) for k in names}) == b
