"""F12 and ``blender -b`` renders: export, render in worker threads, report progress, answer cancel.

:func:`render_final` takes the RenderEngine instance only to talk to Blender
(``test_break``, ``update_progress``, ``update_stats``, ``report``, results); the
work itself is the core's ``integrator.render_image``.

Lifecycle: ``render_final`` never raises into Blender. Whatever ends it early (Blender's cancel,
an exception, Ctrl+C in a headless ``bpy`` process, which raises KeyboardInterrupt in the main
thread) the worker thread is told to stop and joined before it returns, and the image is written
once (black when there is no image). KeyboardInterrupt is not re-raised: Blender would only print
it as a script error in ``ILV_PREVIEW.render`` and go on, so it ends the render with a "render
interrupted" error report instead (in the ``bpy`` module an error report makes
``bpy.ops.render.render`` raise RuntimeError, which stops the script that rendered).

Memory: the last F12's ILV cache is kept for the next F12 (a camera move reuses its records), but
without its render context: the BVH, the scene model and the material tables are rebuilt by
every F12 anyway, so keeping them would only hold the memory (``_keep_records_only``). Once they
are freed, glibc's heap is trimmed (``return_freed_memory``): it keeps freed blocks as the process's
own otherwise, and the RSS stays where the render's peak left it.
"""
from __future__ import annotations

import ctypes
import logging
import queue
import sys
import threading
import time
import traceback

import numpy as np

from .compat import pass_name
from ..denoise import ALBEDO_PASS, NOISY_PASS, NORMAL_PASS, denoise_render, get_denoiser
from ..environment import Environment
from ..integrator import COMPONENTS, PASSES, Cancelled, RenderContext
from ..integrator.context import check_cancel
from ..methods import render

log = logging.getLogger("ilv_preview")
# The ILV cache of the last F12 render: kept while geometry, lights and materials do not change,
# so a render after only the camera moved reuses its records.
_LAST_CACHE = {"cache": None}
POLL_SECONDS = 0.05
# How long an ended render waits for its worker to answer the stop: within a batch of rays, or once
# numba has compiled a kernel (the first render after an update); a bound for a worker that hangs.
STOP_SECONDS = 120.0


def free_last_cache():
    """Forget the last F12 render's ILV cache (its records); whether there was one.
    Called on file load and on unregister, and by the Clear Caches operator."""
    had = _LAST_CACHE["cache"] is not None
    _LAST_CACHE["cache"] = None
    if had:
        return_freed_memory()
    return had


def return_freed_memory():
    """Give the memory the process freed back to the system (glibc's ``malloc_trim``): freed blocks
    below the top of the heap stay in the process otherwise (after F12 on a 1.3M-triangle scene,
    0.6 GB of RSS that nothing used). Linux with glibc only; elsewhere nothing happens."""
    if not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL(None).malloc_trim(0)  # the process's own symbols: glibc's, where it is the C library
    except (OSError, AttributeError):  # another C library (musl) has no malloc_trim
        pass


def pass_names():
    return tuple(pass_name(PASSES[c]) for c in COMPONENTS)


# OpenImageDenoise's passes as Cycles declares them (its add-on's engine.py): name, channels, chan_id, type
DENOISE_PASSES = ((NOISY_PASS, 4, "RGBA", "COLOR"), (NORMAL_PASS, 3, "XYZ", "VECTOR"),
                  (ALBEDO_PASS, 3, "RGB", "COLOR"))


def denoise_wanted(scene):
    """Whether F12 of ``scene`` denoises (Sampling > Render > Denoise, ``use_denoising``)."""
    return bool(getattr(getattr(scene, "ilv_preview", None), "use_denoising", False))


def register_passes(engine, scene, view_layer):
    """Declare the component passes for the compositor (``RenderEngine.update_render_passes``), and
    the denoising passes while Denoise is on (as Cycles does)."""
    engine.register_pass(scene, view_layer, "Combined", 4, "RGBA", "COLOR")
    for name in pass_names():
        engine.register_pass(scene, view_layer, name, 3, "RGB", "COLOR")
    if denoise_wanted(scene):
        for name, channels, chan_id, kind in DENOISE_PASSES:
            engine.register_pass(scene, view_layer, name, channels, chan_id, kind)


def add_passes(engine, view_layer_name, denoise=False):
    """Create the component passes (and with ``denoise`` the denoising passes) in the render result
    (before ``begin_result``)."""
    for name in pass_names():
        engine.add_pass(name, 3, "RGB", layer=view_layer_name)
    for name, channels, chan_id, _kind in DENOISE_PASSES if denoise else ():
        engine.add_pass(name, channels, chan_id, layer=view_layer_name)


def _keep_records_only():
    """Let the kept cache hold what reuses and validates its records only: the records and their 5D
    structure, its key (a digest of the scene and the settings), bounds and settings. Its render
    context (BVH, scene model, materials) is let go, after any F12 (a cancelled or failed one had
    rebound it too): the next F12 builds its own, and ``ILVCache.reuse_or_new`` binds the records
    to it (``rebind``) when the key matches."""
    cache = _LAST_CACHE["cache"]
    if cache is not None:
        cache.ctx = None


def _report(engine, level, message):
    log.warning(message) if level != "INFO" else log.info(message)
    try:
        engine.report({level}, "ILV Preview: " + message)
    except Exception:  # reporting must never break a render
        print("ILV Preview:", message)


DIAGNOSTIC_PASSES = ("ILV Weight", "ILV Records")


def _write_image(engine, width, height, passes=None, combined=None, diagnostics=None, extra=None):
    """Write the image and its passes (core rows are top-down, Blender's bottom-up); ``extra``:
    {pass name: (H, W, 3) image} (the denoising passes; an RGBA pass gets alpha 1)."""
    result = engine.begin_result(0, 0, width, height)
    try:
        layer = result.layers[0]
        rgba = np.zeros((height, width, 4), np.float32)
        rgba[..., 3] = 1.0
        if combined is not None:
            rgba[..., :3] = combined
        layer.passes["Combined"].rect = _rows_up(rgba)
        for comp in COMPONENTS if passes is not None else ():
            render_pass = _find_pass(layer, pass_name(PASSES[comp]))
            if render_pass is not None:
                render_pass.rect = _rows_up(passes[comp])
        for name, image in (diagnostics or {}).items():
            render_pass = _find_pass(layer, name)
            if render_pass is not None:
                render_pass.rect = _rows_up(image[..., None])
        for name, image in (extra or {}).items():
            render_pass = _find_pass(layer, name)
            if render_pass is not None:
                channels = next((c for n, c, _i, _k in DENOISE_PASSES if n == name), image.shape[-1])
                full = np.ones((height, width, channels), np.float32)
                full[..., :3] = image
                render_pass.rect = _rows_up(full)
    finally:
        engine.end_result(result)


def _rows_up(image):
    return np.ascontiguousarray(image[::-1], np.float32).reshape(-1, image.shape[-1])


def _find_pass(layer, name):
    for render_pass in layer.passes:
        if render_pass.name == name:
            return render_pass
    return None


class _Output:
    """The render result of one F12: written once, black if nothing else was (``finish``)."""

    def __init__(self, engine):
        self.engine, self.size, self.written = engine, None, False

    def write(self, **images):
        self.written = True  # once, even if writing fails: Blender keeps what it got
        _write_image(self.engine, *self.size, **images)

    def finish(self):
        if not self.written and self.size is not None:
            self.write()

    def leave_to_blender(self):
        """A cancelled render: Blender keeps what it has, nothing is written."""
        self.written = True


def render_final(engine, depsgraph):
    """Body of ``RenderEngine.render``: never raises into Blender (KeyboardInterrupt included), never
    leaves its worker running, writes the image once (see the module docstring)."""
    out = _Output(engine)
    try:
        _render(engine, depsgraph, out)
    except KeyboardInterrupt:  # Ctrl+C in a headless bpy process: the worker is stopped by now
        _report(engine, "ERROR", "render interrupted (Ctrl+C)" + ("" if out.written else "; the image is black"))
    except Exception as exc:  # noqa: BLE001 - a bug must not leave a traceback in the user's session
        _report(engine, "ERROR", f"render failed ({exc})" + ("" if out.written else "; the image is black"))
        log.debug(traceback.format_exc())
    # what ends every render, each step once, whatever the one before did: Ctrl+C can also land
    # here, once the work is done (the render was short), and must not leave as a traceback either
    interrupted = False
    for step in (out.finish, _keep_records_only, return_freed_memory):  # (memory: the BVH went with _render)
        try:
            step()
        except KeyboardInterrupt:
            interrupted = True
        except Exception as exc:  # noqa: BLE001 - Blender keeps its own (empty) result
            log.warning("ILV Preview: %s failed at the end of the render (%s)", step.__name__, exc)
    if interrupted:
        _report(engine, "ERROR", "render interrupted (Ctrl+C) as it ended")


def _render(engine, depsgraph, out):
    from .export import export_scene, render_resolution  # noqa: PLC0415
    from .properties import render_threads, session_settings  # noqa: PLC0415

    scene = depsgraph.scene
    out.size = width, height = render_resolution(scene)
    try:
        model = export_scene(depsgraph)
    except Exception as exc:  # an exporter bug must not leave a traceback in the user's session
        _report(engine, "ERROR", f"scene export failed ({exc}); the image is black")
        log.debug(traceback.format_exc())
        return
    for message in model.messages:
        _report(engine, "WARNING", message)
    if model.camera is None:
        _report(engine, "ERROR", "the scene has no camera; the image is black")
        return
    from ..camera import view_problem  # noqa: PLC0415
    problem = view_problem(model.camera, "camera")
    if problem is not None:  # a NaN or zero-scale camera: no ray can be made
        _report(engine, "ERROR", problem + "; the image is black")
        return
    if model.triangle_count == 0 and len(model.lights) == 0:
        _report(engine, "WARNING", "nothing to render: the image shows the world only")
    elif (len(model.lights) == 0 and not (model.materials.emission.max(initial=0) > 0)
          and Environment.from_scene(model).is_black):
        _report(engine, "WARNING", "the scene has no lights, no emissive materials and a black world: the image is black")
    props = getattr(scene, "ilv_preview", None)
    if props is not None:
        st, method, ilv = session_settings(scene)  # read anew on every F12: changed settings apply
    else:  # the add-on's properties are not registered (a script registered the engine alone)
        from ..ilv import ILVSettings  # noqa: PLC0415
        from ..settings import RenderSettings  # noqa: PLC0415

        st, ilv, method = RenderSettings().with_(threads=render_threads(scene.render)), ILVSettings(), "ilv"

    denoiser = get_denoiser() if st.denoise else None
    if denoiser is not None and not denoiser.available:  # say so, render undenoised
        _report(engine, "WARNING", f"{denoiser.message}; the image is undenoised")
        denoiser = None
    add_passes(engine, depsgraph.view_layer.name, denoise=denoiser is not None)
    diagnostics = bool(getattr(props, "diagnostics", False)) and method == "ilv"
    if diagnostics:
        for name in DIAGNOSTIC_PASSES:
            engine.add_pass(name, 1, "X", layer=depsgraph.view_layer.name)
    engine.update_stats("", "ILV Preview | building the ray tracer")
    from .. import jit  # noqa: PLC0415
    if not jit.available():  # numba missing: say what to do, no traceback
        _report(engine, "ERROR", jit.status() + "; the image is black")
        return
    log.info("ILV Preview render: %s", jit.status())
    ctx = RenderContext.build(model)

    def work(progress, cancel):
        result, cache = render(ctx, model.camera, st, method, cache=_LAST_CACHE["cache"], ilv_settings=ilv,
                               progress=progress, cancel=cancel, diagnostics=diagnostics)
        if cache is not None and not cancel():  # a worker the stop gave up on keeps nothing
            _LAST_CACHE["cache"] = cache
        combined, extra, problem = result.combined, None, None
        if denoiser is not None:  # (a cancelled render raised Cancelled above: no denoise)
            combined, extra, problem = denoise_render(ctx, model.camera, st, combined, denoiser, cancel)
            check_cancel(cancel)
        return result, combined, extra, problem

    outcome = _run_in_worker(engine, work, method)
    if "error" in outcome:
        _report(engine, "ERROR", f"render failed: {outcome['error']}")
        log.debug(outcome["trace"])
        return
    if outcome.get("cancelled"):
        _report(engine, "INFO", "render cancelled")
        out.leave_to_blender()
        return
    result, combined, extra, problem = outcome["result"]
    for message in ctx.render_messages():  # met while shading (once each)
        _report(engine, "WARNING", message)
    if problem:
        _report(engine, "WARNING", problem)
    out.write(passes=result.passes, combined=combined, diagnostics=result.diagnostics, extra=extra)
    stats = result.stats
    line = f"ILV Preview | {method.upper()} | {stats['seconds']:.2f} s | {stats['rays'] / 1e6:.1f} M rays"
    if "records" in stats:
        line += (f" | {stats['records']} records ({stats['records_created']} new) | "
                 f"mean weight {stats['mean_weight']:.2f}")
    if extra and not problem:
        line += " | denoised"
    engine.update_stats("", line)
    _report(engine, "INFO", line.replace("ILV Preview | ", "rendered " + f"{width}x{height} "))


def _run_in_worker(engine, work, method):
    """``work(progress, cancel)`` in a worker thread while this (Blender's) thread reports progress and
    answers Blender's cancel. Returns {"result": ...}, {"cancelled": True} or {"error", "trace"}.

    Whatever ends the wait (an exception, KeyboardInterrupt) first tells the worker to stop and
    waits for it (``_stop``), then goes on up: nothing of the render runs once ``render()`` returned.
    The wait is on an Event the worker sets, not on ``Thread.join``: a join that KeyboardInterrupt
    cuts short marks the thread stopped while it still runs (CPython 3.11's ``_wait_for_tstate_lock``)."""
    done_tiles = queue.Queue()
    cancel_flag, finished = threading.Event(), threading.Event()
    outcome = {}

    def worker():
        try:
            outcome["result"] = work(lambda done, total: done_tiles.put((done, total)), cancel_flag.is_set)
        except Cancelled:
            outcome["cancelled"] = True
        except BaseException as exc:  # noqa: BLE001 - reported by the main thread
            outcome["error"] = exc
            outcome["trace"] = traceback.format_exc()
        finally:
            finished.set()

    t0 = time.perf_counter()
    thread = threading.Thread(target=worker, name="ilv-final-render", daemon=True)
    thread.start()
    try:
        ended = False
        while not ended:
            ended = finished.wait(POLL_SECONDS)
            if not ended and engine.test_break():
                cancel_flag.set()
            last = None  # the latest progress (the last of it once the worker ended)
            while not done_tiles.empty():
                last = done_tiles.get_nowait()
            if last:
                done, total = last
                engine.update_progress(done / total)
                engine.update_stats("", f"ILV Preview | {method.upper()} | tile {done}/{total} | "
                                        f"{time.perf_counter() - t0:.1f} s")
    finally:
        cancel_flag.set()
        _stop(thread, finished)
    return outcome


def _stop(thread, finished, seconds=STOP_SECONDS):
    """Wait up to ``seconds`` for the worker (already told to stop) to finish, then for its thread to
    end. A second Ctrl+C does not cut the wait short: the worker answers its cancel within a batch
    of rays, well under a second."""
    deadline = time.monotonic() + seconds
    while not finished.is_set() and time.monotonic() < deadline:
        try:
            finished.wait(POLL_SECONDS)
        except KeyboardInterrupt:
            log.warning("ILV Preview: still stopping the render thread")
    if not finished.is_set():
        log.error("ILV Preview: the render thread did not stop within %.0f s", seconds)
        return
    try:
        thread.join(seconds)  # it only returns now
    except KeyboardInterrupt:
        log.warning("ILV Preview: interrupted while the render thread ended")
