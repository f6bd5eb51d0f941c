"""The viewport's worker thread: it drives a ViewportSession and publishes the newest image.

Plain Python (no bpy): takes the latest camera and scene model, runs
``ViewportSession.step`` in its own thread (it never touches bpy or the depsgraph)
and publishes the newest image with a version number. The Blender side
(``blender/viewport.py``) posts cameras and scene models and draws what it publishes.

With the session's ``settings.denoise`` on, a view that has stayed still is denoised with
OpenImageDenoise (``denoise.py``) on a thread of its own (never in the worker's step, never in
``view_draw``): first after :data:`DENOISE_START_FRAMES` still frames, then at most once every
:data:`DENOISE_INTERVAL_S` while refinement goes on, as Cycles' viewport scheduler does
(``render_scheduler.cpp``: the denoiser runs at its start sample, then about once a second). A
denoised image is published (a new version) only while the view, the scene and the settings are
those it was made from; until the view changes, the refined frames feed the next denoise and the
denoised image stays on screen.
"""
from __future__ import annotations

import logging
import threading
import time
import traceback
import weakref

from . import jit

log = logging.getLogger("ilv_preview")
# Still frames before the first denoise. Cycles starts at sample 1, whose image has a sample in
# every pixel; here the first frame of a still view already is complete (reprojected and
# filled), so a small count suffices. It is 3, not 1: a drag that pauses for a frame or two
# (common at 10-30 fps) must not start a 250-800 ms denoise that takes the cores from the frames
# that follow; three frames are 0.1-0.3 s of stillness, below the moment a user waits for.
DENOISE_START_FRAMES = 3
DENOISE_INTERVAL_S = 1.0  # at most one denoise a second while a still view refines (Cycles' scheduler)
_WORKERS = weakref.WeakSet()  # live viewport workers (the clear-caches operator reaches them here)


def clear_viewport_caches():
    """Ask every live viewport to forget its cached points and records (done on its own thread)."""
    for worker in list(_WORKERS):
        worker.request_clear()
    return len(_WORKERS)


def stop_all(timeout=2.0):
    """Stop every live viewport worker (add-on unregister): no thread outlives the add-on."""
    for worker in list(_WORKERS):
        worker.stop(timeout)


class ViewportWorker:
    """Runs a session's frames on its own thread. ``error``: what the last frame could not do in one
    line (an exception, or why the view cannot be rendered), None once a frame succeeds.
    ``messages``: what the user should hear of once (a missing denoiser, a denoise that failed),
    each once. ``denoiser``: an object like ``denoise.Denoiser`` (``denoise.get_denoiser()`` by default)."""

    def __init__(self, make_session, denoiser=None):
        self._make_session = make_session
        self._denoiser = denoiser
        self.messages = []
        self._view = 0                # changes with the camera, the scene, the settings, the overlay
        self._overlay = None
        self._denoised_view = None    # the view whose denoised image is on screen
        self._denoise_wanted = False  # the last frame's settings asked for denoising
        self._denoise_ms = None       # how long the last denoise took (aux images included)
        self._denoise_problem = None  # why this worker cannot denoise (the library is missing)
        self._denoise_cond = threading.Condition()
        self._denoise_request = None  # (view, ctx, camera, image): the newest still image
        self._denoise_last = (None, 0.0)  # (view, start time) of the last denoise
        self._denoise_thread = None
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._camera = None
        self._scene = None
        self._settings = None
        self._options = {}
        self.session = None
        self.image = None
        self.version = 0
        self.stats = {}
        self.error = None
        self.paused = False
        self.idle = True          # nothing left to do for the current camera
        self._last_camera = None
        self._still_frames = 0
        self._stop = False
        self._clear = False
        self._last_publish = None
        self._fps = None
        self._thread = threading.Thread(target=self._run, name="ilv-viewport", daemon=True)
        self._thread.start()
        _WORKERS.add(self)

    # -- main thread -------------------------------------------------------------------
    def post(self, camera=None, scene=None, settings=None, **options):
        """Hand over the newest camera, scene model and/or settings (the latest wins); never blocks
        on rendering. ``settings`` are ``ViewportSession.configure``'s arguments
        (render settings, method, ILV settings): the next frame uses them."""
        with self._lock:
            if camera is not None:
                self._camera = camera
            if scene is not None:
                self._scene = scene
            if settings is not None:
                self._settings = tuple(settings)
            self._options.update(options)
            self.idle = False
        self._wake.set()

    def set_paused(self, paused):
        """Pause or resume refining (resuming wakes the worker: the view may not have changed)."""
        paused = bool(paused)
        if paused != self.paused:
            self.paused = paused
            if not paused:
                with self._lock:
                    self.idle = False
                self._wake.set()

    def request_clear(self):
        """Forget cached points and records before the next frame (then every pixel is recomputed)."""
        with self._lock:
            self._clear = True
            self.idle = False
        self._wake.set()

    def latest(self):
        with self._lock:
            return self.image, self.version, dict(self.stats)

    def stop(self, timeout=2.0):
        self._stop = True
        self._wake.set()
        with self._denoise_cond:
            self._denoise_cond.notify_all()
        self._thread.join(timeout)
        if self._denoise_thread is not None:
            self._denoise_thread.join(timeout)
        if self.session is not None and not self._thread.is_alive():
            self.session.close()

    # -- worker thread -----------------------------------------------------------------
    def _run(self):
        while not self._stop:
            if not self._wake.wait(0.1):
                continue  # nothing new and nothing left to refine
            if self._stop:
                return
            with self._lock:
                camera, options = self._camera, dict(self._options)
                self._wake.clear()
                if camera is None or self.paused:
                    continue  # the scene model and a clear request wait for the first camera / resume
                scene, self._scene = self._scene, None
                settings, self._settings = self._settings, None
                clear, self._clear = self._clear, False
            overlay = options.pop("overlay", None) or "NONE"
            fresh = overlay != self._overlay  # a new picture: the denoised one of the last no longer fits
            self._overlay = overlay
            try:
                if scene is not None:
                    if self.session is None:
                        jit.require()  # numba missing: one line in the status bar and the log (below)
                        self.session = self._make_session(scene)
                        # (the first session after an install also compiles the kernels: seconds, once)
                        log.info("ILV Preview viewport: %s", jit.status())
                    else:
                        # an edit of some objects keeps the cached light it cannot reach (edits.py)
                        edit = self.session.update_scene(scene)
                        if not edit.empty:
                            log.info("ILV Preview viewport: %s%s", edit.reason,
                                     "" if edit.full else f" ({', '.join(edit.objects)}): kept {edit.points_kept} "
                                     f"points, dropped {edit.points_dropped} points and {edit.records_dropped} records")
                            self._still_frames = 0  # refine the edited picture again
                            fresh = True
                if self.session is None:
                    with self._lock:  # keep the settings for the session the first scene makes
                        self._settings = self._settings or settings
                    continue
                if settings is not None and self.session.configure(*settings):
                    log.info("ILV Preview viewport: settings changed, the caches start again")
                    self._still_frames = 0
                    fresh = True
                    self._last_camera = None  # refine the new picture again
                if clear:
                    self.session.clear_caches()
                    self._still_frames = 0
                    fresh = True
                    self._last_camera = None  # refine the fresh picture again
                res = self.session.step(camera, **options)
                problem = res.stats.get("message")  # a view that cannot be rendered: a black frame
                image = res.image if overlay == "NONE" or problem else self.session.overlay(overlay, res.image)
            except Exception as exc:  # never let the worker die silently
                plain = isinstance(exc, jit.Unavailable)  # numba missing: the message says what to do
                self.error = str(exc) if plain else f"{type(exc).__name__}: {exc}"
                log.error("ILV Preview viewport: %s%s", self.error, "" if plain else "\n" + traceback.format_exc())
                time.sleep(0.2)
                continue
            if problem != self.error and problem is not None:
                log.warning("ILV Preview viewport: %s: showing a black frame", problem)
            self.error = problem  # a good frame ends the last one's error in the status line
            same = camera is self._last_camera
            self._still_frames = self._still_frames + 1 if same else 0
            self._last_camera = camera
            now = time.perf_counter()
            if self._last_publish is not None and not same:
                rate = 1.0 / max(now - self._last_publish, 1e-6)
                self._fps = rate if self._fps is None else 0.8 * self._fps + 0.2 * rate
            self._last_publish = now
            denoise = (problem is None and overlay == "NONE"
                       and bool(getattr(getattr(self.session, "settings", None), "denoise", False)))
            stats = dict(res.stats, fps=self._fps)
            if denoise and self._denoise_problem:
                stats["denoise_problem"] = self._denoise_problem
            with self._lock:
                if fresh or not same:
                    self._view += 1
                view = self._view
                self._denoise_wanted = denoise
                if not denoise:
                    self._denoised_view = None
                if self._denoised_view == view:  # the denoised image stays until the next one or a new view
                    self.stats = dict(stats, denoised=True, denoise_ms=self._denoise_ms)
                else:
                    self.image = image
                    self.version += 1
                    self.stats = stats
                # keep refining a still view until every pixel got several samples
                converged = problem is not None or (same and self._still_frames >= self._refine_frames(options))
                self.idle = converged and self._camera is camera
            if denoise and self._still_frames >= DENOISE_START_FRAMES and self._denoise_problem is None:
                self._offer_denoise(view, camera, res.image)
            if not self.idle:
                self._wake.set()

    # -- denoise thread ----------------------------------------------------------------
    def _offer_denoise(self, view, camera, image):
        """Hand the newest still image to the denoise thread (the newest wins; never waits)."""
        with self._denoise_cond:
            self._denoise_request = (view, self.session.ctx, camera, image)
            if self._denoise_thread is None:
                self._denoise_thread = threading.Thread(target=self._denoise_loop, name="ilv-denoise", daemon=True)
                self._denoise_thread.start()
            self._denoise_cond.notify_all()

    def _next_denoise(self):
        """The request to denoise now: the newest, once the last denoise of its view is
        :data:`DENOISE_INTERVAL_S` old (a new view's first at once); None when stopping."""
        with self._denoise_cond:
            while not self._stop:
                request = self._denoise_request
                if request is None:
                    self._denoise_cond.wait(0.5)
                    continue
                last_view, started = self._denoise_last
                wait = DENOISE_INTERVAL_S - (time.perf_counter() - started) if last_view == request[0] else 0.0
                if wait > 0:
                    self._denoise_cond.wait(wait)  # a newer request may come meanwhile: read again
                    continue
                self._denoise_request = None
                self._denoise_last = (request[0], time.perf_counter())
                return request
        return None

    def _denoise_loop(self):
        from .denoise import denoise_view, get_denoiser  # noqa: PLC0415

        denoiser = self._denoiser if self._denoiser is not None else get_denoiser()
        aux_view, aux = None, None  # the first hit's albedo and normal of the view last denoised
        while True:
            request = self._next_denoise()
            if request is None:
                return
            view, ctx, camera, image = request
            if not denoiser.available:  # (the library is loaded here, off the worker's thread)
                self._denoise_problem = denoiser.message
                self._say_once(f"{denoiser.message}; the viewport is shown undenoised")
                return
            if self._view != view:
                continue  # the view changed while this waited
            t0 = time.perf_counter()
            try:
                out, aux = denoise_view(ctx, camera, image, denoiser, aux=aux if aux_view == view else None)
            except Exception as exc:  # noqa: BLE001 - one message, the undenoised image, the next one tried
                self._say_once(f"denoising failed ({exc}); the viewport is shown undenoised")
                log.debug(traceback.format_exc())
                aux_view = None
                continue
            aux_view = view
            with self._lock:
                if self._view != view or not self._denoise_wanted or self._stop:  # changed meanwhile
                    continue
                self.image = out
                self.version += 1
                self._denoised_view = view
                self._denoise_ms = 1000 * (time.perf_counter() - t0)
                self.stats = dict(self.stats, denoised=True, denoise_ms=self._denoise_ms)

    def _say_once(self, message):
        if message not in self.messages:
            self.messages.append(message)
            log.warning("ILV Preview viewport: %s", message)

    @staticmethod
    def _refine_frames(options):
        fraction = options.get("fraction") or 0.08
        return int(16 / max(fraction, 1e-3))  # about 16 samples a pixel


def stats_line(stats, paused=False, idle=False):
    """The viewport's status text: frame time and rate, share of pixels recomputed, records, state."""
    state = "Paused" if paused else ("Converged" if idle else "Refining")
    parts = ["ILV Preview", f"{stats.get('ms', 0):.0f} ms"]
    if stats.get("fps"):
        parts.append(f"{stats['fps']:.1f} fps")
    if "pixel_share" in stats:
        parts.append(f"{100 * stats['pixel_share']:.1f} % px recomputed")
    if "records" in stats:
        parts.append(f"{stats['records']} records")
    parts.append(state)
    if stats.get("denoised"):
        parts.append("Denoised")
    elif stats.get("denoise_problem"):
        parts.append("Denoise not available")
    return " | ".join(parts)
