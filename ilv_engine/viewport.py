"""The viewport's Rendered mode: a worker thread drives the ViewportSession; view_draw never waits.

* ``ViewportWorker`` (plain Python, tested headless): takes the latest camera and
  scene model, runs ``ViewportSession.step`` in its own thread (it never touches
  bpy or the depsgraph) and publishes the newest image with a version number.
* ``ViewportController`` (the Blender side, one per RenderEngine instance):
  ``view_update`` exports what changed on the main thread and hands a new scene
  model to the worker; ``view_draw`` builds the camera from the region, posts it,
  draws the latest image as a float texture and asks for redraws while work remains.
"""
from __future__ import annotations

import logging
import threading
import time
import traceback
import weakref

log = logging.getLogger("ilv_preview")

# The viewport shows a first picture at once and stays responsive while records are still being
# made: at most this many ILV records a frame (about 5 ms each on one core at 32 x 64 cells).
# Cornell Box 1 at 512 x 512, still camera: first picture after 1.4 s (relMSE 0.12), 0.0064 after
# 36 s; without it the first picture took 13-30 s (see the issue notes). While the camera moves,
# the records thread makes them (up to this many) beside the next frame, until the next moving
# frame hands over its own points (session.py, ``DEFER_RECORDS``): moving frames stay short, the
# records come over more frames.
VIEWPORT_RECORDS_PER_FRAME = 64
_WORKERS = weakref.WeakSet()  # live viewport workers (the clear-caches operator reaches them here)
_CONTROLLERS = weakref.WeakSet()  # live viewport controllers (the redraw timer polls them)
REDRAW_POLL_SECONDS = 1.0 / 30.0


def clear_viewport_caches():
    """Ask every live viewport to forget its cached points and records (done on its own thread)."""
    for worker in list(_WORKERS):
        worker.request_clear()
    return len(_WORKERS)


class ViewportWorker:
    def __init__(self, make_session):
        self._make_session = make_session
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._camera = None
        self._scene = None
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
    def post(self, camera=None, scene=None, **options):
        """Hand over the newest camera and/or scene model (the latest wins); never blocks on rendering."""
        with self._lock:
            if camera is not None:
                self._camera = camera
            if scene is not None:
                self._scene = scene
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
                clear, self._clear = self._clear, False
            overlay = options.pop("overlay", None) or "NONE"
            try:
                if scene is not None:
                    if self.session is None:
                        self.session = self._make_session(scene)
                        from . import jit  # noqa: PLC0415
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
                    continue
                if clear:
                    self.session.clear_caches()
                    self._still_frames = 0
                    self._last_camera = None  # refine the fresh picture again
                res = self.session.step(camera, **options)
                image = res.image if overlay == "NONE" else self.session.overlay(overlay, res.image)
            except Exception as exc:  # never let the worker die silently
                self.error = f"{type(exc).__name__}: {exc}"
                log.error("ILV Preview viewport: %s\n%s", self.error, traceback.format_exc())
                time.sleep(0.2)
                continue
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
                converged = same and self._still_frames >= self._refine_frames(options)
                self.idle = converged and self._camera is camera
            if not self.idle:
                self._wake.set()

    @staticmethod
    def _refine_frames(options):
        fraction = options.get("fraction") or 0.08
        return int(16 / max(fraction, 1e-3))  # about 16 samples a pixel


class ViewportController:
    """Blender glue for one viewport engine instance."""

    def __init__(self):
        self.worker = None
        self.texture = None
        self.messages = []
        self.drawn_version = -1
        _CONTROLLERS.add(self)

    def needs_redraw(self):
        """A newer image than the one drawn is waiting."""
        return self.worker is not None and self.worker.version != self.drawn_version

    def free(self):
        if self.worker is not None:
            self.worker.stop()
        self.worker = None
        if self.texture is not None:
            self.texture.free()

    def view_update(self, engine, context, depsgraph):
        from .export import export_scene  # noqa: PLC0415
        from .properties import ilv_settings_from_properties, settings_from_properties  # noqa: PLC0415
        from .session import ViewportSession  # noqa: PLC0415

        props = depsgraph.scene.ilv_preview
        ensure_redraw_timer()
        if self.worker is None:
            st, ilv = settings_from_properties(props), ilv_settings_from_properties(props)
            method = "ilv" if props.method == "ILV" else "rc"
            self.worker = ViewportWorker(lambda scene: ViewportSession(
                scene, st, method, ilv, progressive=True, records_per_frame=VIEWPORT_RECORDS_PER_FRAME))
            changed = True
        else:
            changed = any(_affects_light_transport(u) for u in depsgraph.updates)
        self.worker.set_paused(props.viewport_pause)
        if changed:
            try:
                model = export_scene(depsgraph, camera=False)
            except Exception as exc:  # noqa: BLE001
                engine.report({"ERROR"}, f"ILV Preview: scene export failed: {exc}")
                return
            for m in model.messages:
                if m not in self.messages:
                    self.messages.append(m)
                    engine.report({"WARNING"}, "ILV Preview: " + m)
            self.worker.post(scene=model)

    def view_draw(self, engine, context, depsgraph):
        from .draw import ImageTexture  # noqa: PLC0415
        from .export import camera_from_view  # noqa: PLC0415

        if self.worker is None:
            return
        region, rv3d = context.region, context.region_data
        props = depsgraph.scene.ilv_preview
        ps = max(1, int(props.viewport_pixel_size))
        w, h = max(1, region.width // ps), max(1, region.height // ps)
        camera = camera_from_view(rv3d.view_matrix, rv3d.window_matrix, w, h, rv3d.is_perspective)
        options = {"fraction": props.viewport_fraction if props.viewport_budget == "FRACTION" else None,
                   "budget_ms": props.viewport_budget_ms if props.viewport_budget == "TIME" else None,
                   "overlay": props.viewport_overlay}
        last = getattr(self, "_posted", None)
        if last is None or not _same(last[0], camera) or last[1] != options:
            self.worker.post(camera=camera, **options)
            self._posted = (camera, options)
        image, version, stats = self.worker.latest()
        if image is not None:
            if self.texture is None:
                self.texture = ImageTexture()
            self.texture.update(image, version)
            self.drawn_version = version
            engine.bind_display_space_shader(depsgraph.scene)
            self.texture.draw(0, 0, region.width, region.height)
            engine.unbind_display_space_shader()
        if stats:
            engine.update_stats("", stats_line(stats, self.worker.paused, self.worker.idle))
        if self.worker.error:
            engine.update_stats("", "ILV Preview | error: " + self.worker.error)
        # no tag_redraw() here: redrawing while the worker has nothing new took the CPU from it
        # (2.5-3x slower worker frames in Blender's window on llvmpipe); the redraw timer asks for
        # a redraw when a new image is waiting


def _poll_redraws():
    """Timer (main thread): redraw rendered 3D views whose engine has a new image waiting."""
    try:
        import bpy  # noqa: PLC0415

        if any(c.needs_redraw() for c in list(_CONTROLLERS)):
            for window in bpy.context.window_manager.windows:
                for area in window.screen.areas:
                    if area.type == "VIEW_3D" and getattr(area.spaces.active.shading, "type", "") == "RENDERED":
                        area.tag_redraw()
    except Exception:  # noqa: BLE001  (a timer must never raise into Blender)
        log.debug("ILV Preview redraw timer: %s", traceback.format_exc())
    return REDRAW_POLL_SECONDS if len(_CONTROLLERS) else None


def ensure_redraw_timer():
    import bpy  # noqa: PLC0415

    if not bpy.app.timers.is_registered(_poll_redraws):
        bpy.app.timers.register(_poll_redraws, first_interval=REDRAW_POLL_SECONDS, persistent=True)


def stop_redraw_timer():
    import bpy  # noqa: PLC0415

    if bpy.app.timers.is_registered(_poll_redraws):
        bpy.app.timers.unregister(_poll_redraws)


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


def _same(a, b):
    import numpy as np  # noqa: PLC0415

    return (a.width == b.width and a.height == b.height and np.array_equal(a.view_matrix, b.view_matrix)
            and np.array_equal(a.projection_matrix, b.projection_matrix))


def _affects_light_transport(update):
    """Whether a depsgraph update changes what is lit (a camera-only change keeps every cache)."""
    import bpy  # noqa: PLC0415

    id_ = update.id
    if isinstance(id_, bpy.types.Object):
        return id_.type != "CAMERA" and (update.is_updated_geometry or update.is_updated_transform
                                         or update.is_updated_shading)
    if isinstance(id_, (bpy.types.Camera, bpy.types.Scene, bpy.types.Collection, bpy.types.ViewLayer)):
        return isinstance(id_, bpy.types.Collection)
    return True  # meshes, materials, lights, worlds, node trees, images ...
