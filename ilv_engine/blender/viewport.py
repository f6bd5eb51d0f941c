"""The viewport's Rendered mode, Blender side: a worker thread (``worker.ViewportWorker``, no bpy)
drives the ViewportSession; view_draw never waits.

``ViewportController`` (one per RenderEngine instance): ``view_update`` re-reads the
render settings (as Cycles does on every update) and exports what changed on the main
thread, handing both to the worker; ``view_draw`` builds the camera from the region,
posts it, draws the latest image as a float texture and lets the redraw timer ask for
redraws while work remains.
"""
from __future__ import annotations

import logging
import traceback
import weakref

import numpy as np

log = logging.getLogger("ilv_preview")

# The viewport shows a first picture at once and stays responsive while records are still being
# made: at most this many ILV records a frame (about 5 ms each on one core at 32 x 64 cells).
# Cornell Box 1 at 512 x 512, still camera: first picture after 1.4 s (relMSE 0.12), 0.0064 after
# 36 s; without it the first picture took 13-30 s (see the issue notes). While the camera moves,
# the records thread makes them (up to this many) beside the next frame, until the next moving
# frame hands over its own points (session.py, ``DEFER_RECORDS``): moving frames stay short, the
# records come over more frames.
VIEWPORT_RECORDS_PER_FRAME = 64
_CONTROLLERS = weakref.WeakSet()  # live viewport controllers (the redraw timer polls them)
REDRAW_POLL_SECONDS = 1.0 / 30.0


class ViewportController:
    """Blender glue for one viewport engine instance."""

    def __init__(self):
        self.worker = None
        self.texture = None
        self.messages = []
        self.kept_images = {}  # images converted by earlier exports (export.images.ImageCache)
        self.drawn_version = -1
        self.origin = np.zeros(3)  # the posted scene model's origin (SceneModel.origin): views are measured from it
        self._settings = None  # the (render settings, method, ILV settings) last handed to the worker
        _CONTROLLERS.add(self)

    def needs_redraw(self):
        """A newer image than the one drawn is waiting."""
        return self.worker is not None and self.worker.version != self.drawn_version

    def free(self):
        if self.worker is not None:
            self.worker.stop()
        self.worker = None
        self.kept_images.clear()
        if self.texture is not None:
            self.texture.free()

    def view_update(self, engine, context, depsgraph):
        from .export import export_scene  # noqa: PLC0415
        from .properties import session_settings  # noqa: PLC0415
        from ..session import ViewportSession  # noqa: PLC0415
        from ..worker import ViewportWorker  # noqa: PLC0415

        scene = depsgraph.scene
        props = scene.ilv_preview
        ensure_redraw_timer()
        settings = session_settings(scene, viewport=True)
        if self.worker is None:
            self.worker = ViewportWorker(lambda model: ViewportSession(
                model, *self._settings, progressive=True, records_per_frame=VIEWPORT_RECORDS_PER_FRAME))
            changed = True
        else:
            changed = any(_affects_light_transport(u) for u in depsgraph.updates)
        self._post_settings(settings)
        self.worker.set_paused(props.viewport_pause)
        if changed:
            import bpy  # noqa: PLC0415

            for u in depsgraph.updates:  # an image reloaded or edited: read it again
                if isinstance(u.id, bpy.types.Image):
                    self.kept_images.pop(u.id.original.as_pointer(), None)
            try:
                model = export_scene(depsgraph, camera=False, kept_images=self.kept_images)
            except Exception as exc:  # noqa: BLE001
                engine.report({"ERROR"}, f"ILV Preview: scene export failed: {exc}")
                return
            for m in model.messages:
                if m not in self.messages:
                    self.messages.append(m)
                    engine.report({"WARNING"}, "ILV Preview: " + m)
            posted = {"scene": model}
            if not np.array_equal(model.origin, self.origin):
                # the view is measured from the origin too: the new model comes with the last view
                # measured from its origin, so that no frame pairs it with a view from the old one
                last = getattr(self, "_posted", None)
                if last is not None:
                    posted["camera"] = last[0].relative_to(model.origin - self.origin)
                    self._posted = (posted["camera"], last[1])
                self.origin = model.origin
            self.worker.post(**posted)

    def _post_settings(self, settings):
        """Hand the worker the render settings when they differ from the last ones handed over."""
        if settings != self._settings:
            self._settings = settings
            self.worker.post(settings=settings)

    def view_draw(self, engine, context, depsgraph):
        from ..worker import stats_line  # noqa: PLC0415
        from .draw import ImageTexture  # noqa: PLC0415
        from .export import camera_from_view  # noqa: PLC0415
        from .properties import session_settings, viewport_pixel_size  # noqa: PLC0415

        if self.worker is None:
            return
        # the settings once more (view_update reads them too): a change reaches the next frame
        # whether or not Blender sent a depsgraph update for it (cheap: a few dozen properties)
        self._post_settings(session_settings(depsgraph.scene, viewport=True))
        region, rv3d = context.region, context.region_data
        props = depsgraph.scene.ilv_preview
        ps = viewport_pixel_size(props, _preferences(context))
        w, h = max(1, region.width // ps), max(1, region.height // ps)
        camera = camera_from_view(rv3d.view_matrix, rv3d.window_matrix, w, h,
                                  rv3d.is_perspective).relative_to(self.origin)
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


def _preferences(context):
    """Blender's preferences (``context.preferences``; ``bpy.context``'s for a context that lacks them)."""
    prefs = getattr(context, "preferences", None)
    if prefs is None:
        import bpy  # noqa: PLC0415

        prefs = bpy.context.preferences
    return prefs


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
