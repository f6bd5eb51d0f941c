"""The viewport's worker thread: it drives a ViewportSession and publishes the newest image.

Plain Python (no bpy): takes the latest camera and scene model, runs
``ViewportSession.step`` in its own thread (it never touches bpy or the depsgraph)
and publishes the newest image with a version number. The Blender side
(``blender/viewport.py``) posts cameras and scene models and draws what it publishes.
"""
from __future__ import annotations

import logging
import threading
import time
import traceback
import weakref

from . import jit

log = logging.getLogger("ilv_preview")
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
    line (an exception, or why the view cannot be rendered), None once a frame succeeds."""

    def __init__(self, make_session):
        self._make_session = make_session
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
        self._thread.join(timeout)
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
                if self.session is None:
                    with self._lock:  # keep the settings for the session the first scene makes
                        self._settings = self._settings or settings
                    continue
                if settings is not None and self.session.configure(*settings):
                    log.info("ILV Preview viewport: settings changed, the caches start again")
                    self._still_frames = 0
                    self._last_camera = None  # refine the new picture again
                if clear:
                    self.session.clear_caches()
                    self._still_frames = 0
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
            with self._lock:
                self.image = image
                self.version += 1
                self.stats = dict(res.stats, fps=self._fps)
                # keep refining a still view until every pixel got several samples
                converged = problem is not None or (same and self._still_frames >= self._refine_frames(options))
                self.idle = converged and self._camera is camera
            if not self.idle:
                self._wake.set()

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
    return " | ".join(parts)
