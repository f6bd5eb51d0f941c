"""F12 and ``blender -b`` renders: export, render in worker threads, report progress, answer cancel.

:func:`render_final` takes the RenderEngine instance only to talk to Blender
(``test_break``, ``update_progress``, ``update_stats``, ``report``, results); the
work itself is the core's ``integrator.render_image``.
"""
from __future__ import annotations

import logging
import queue
import threading
import time
import traceback

import numpy as np

from .compat import pass_name
from ..environment import Environment
from ..integrator import COMPONENTS, PASSES, Cancelled, RenderContext
from ..methods import render

log = logging.getLogger("ilv_preview")
# The ILV cache of the last F12 render: kept while geometry, lights and materials do not change,
# so a render after only the camera moved reuses its records.
_LAST_CACHE = {"cache": None}
POLL_SECONDS = 0.05


def free_last_cache():
    """Forget the last F12 render's ILV cache (and the ray tracer it holds); whether there was one.
    Called on file load and on unregister, and by the Clear Caches operator."""
    had = _LAST_CACHE["cache"] is not None
    _LAST_CACHE["cache"] = None
    return had


def pass_names():
    return tuple(pass_name(PASSES[c]) for c in COMPONENTS)


def register_passes(engine, scene, view_layer):
    """Declare the component passes for the compositor (``RenderEngine.update_render_passes``)."""
    engine.register_pass(scene, view_layer, "Combined", 4, "RGBA", "COLOR")
    for name in pass_names():
        engine.register_pass(scene, view_layer, name, 3, "RGB", "COLOR")


def add_passes(engine, view_layer_name):
    """Create the component passes in the render result (before ``begin_result``)."""
    for name in pass_names():
        engine.add_pass(name, 3, "RGB", layer=view_layer_name)


def _report(engine, level, message):
    log.warning(message) if level != "INFO" else log.info(message)
    try:
        engine.report({level}, "ILV Preview: " + message)
    except Exception:  # reporting must never break a render
        print("ILV Preview:", message)


DIAGNOSTIC_PASSES = ("ILV Weight", "ILV Records")


def _write_image(engine, width, height, passes=None, combined=None, diagnostics=None):
    """Write the image and its passes (core rows are top-down, Blender's bottom-up)."""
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
    finally:
        engine.end_result(result)


def _rows_up(image):
    return np.ascontiguousarray(image[::-1], np.float32).reshape(-1, image.shape[-1])


def _find_pass(layer, name):
    for render_pass in layer.passes:
        if render_pass.name == name:
            return render_pass
    return None


def render_final(engine, depsgraph):
    """Body of ``RenderEngine.render``: never raises into Blender."""
    from .export import export_scene, render_resolution  # noqa: PLC0415
    from .properties import render_threads, session_settings  # noqa: PLC0415

    scene = depsgraph.scene
    width, height = render_resolution(scene)
    try:
        model = export_scene(depsgraph)
    except Exception as exc:  # an exporter bug must not leave a traceback in the user's session
        _report(engine, "ERROR", f"scene export failed ({exc}); the image is black")
        log.debug(traceback.format_exc())
        _write_black(engine, width, height)
        return
    for message in model.messages:
        _report(engine, "WARNING", message)
    if model.camera is None:
        _report(engine, "ERROR", "the scene has no camera; the image is black")
        _write_black(engine, width, height)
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

    add_passes(engine, depsgraph.view_layer.name)
    diagnostics = bool(getattr(props, "diagnostics", False)) and method == "ilv"
    if diagnostics:
        for name in DIAGNOSTIC_PASSES:
            engine.add_pass(name, 1, "X", layer=depsgraph.view_layer.name)
    engine.update_stats("", "ILV Preview | building the ray tracer")
    from .. import jit  # noqa: PLC0415
    if not jit.available():  # numba missing: say what to do, no traceback
        _report(engine, "ERROR", jit.status() + "; the image is black")
        _write_black(engine, width, height)
        return
    log.info("ILV Preview render: %s", jit.status())
    ctx = RenderContext.build(model)
    done_tiles = queue.Queue()
    cancel_flag = threading.Event()
    outcome = {}

    def progress(done, total):
        done_tiles.put((done, total))

    def worker():
        try:
            outcome["result"], cache = render(ctx, model.camera, st, method, cache=_LAST_CACHE["cache"],
                                              ilv_settings=ilv, progress=progress, cancel=cancel_flag.is_set,
                                              diagnostics=diagnostics)
            if cache is not None:
                _LAST_CACHE["cache"] = cache
        except Cancelled:
            outcome["cancelled"] = True
        except Exception as exc:  # noqa: BLE001
            outcome["error"] = exc
            outcome["trace"] = traceback.format_exc()

    t0 = time.perf_counter()
    thread = threading.Thread(target=worker, name="ilv-final-render", daemon=True)
    thread.start()
    while thread.is_alive():
        thread.join(POLL_SECONDS)
        if engine.test_break():
            cancel_flag.set()
        last = None
        while not done_tiles.empty():
            last = done_tiles.get_nowait()
        if last:
            done, total = last
            engine.update_progress(done / total)
            engine.update_stats("", f"ILV Preview | {method.upper()} | tile {done}/{total} | "
                                    f"{time.perf_counter() - t0:.1f} s")
    if "error" in outcome:
        _report(engine, "ERROR", f"render failed: {outcome['error']}")
        print(outcome["trace"])
        _write_black(engine, width, height)
        return
    if outcome.get("cancelled"):
        _report(engine, "INFO", "render cancelled")
        return
    result = outcome["result"]
    for message in ctx.shading.messages if ctx.shading is not None else ():  # met while shading (once each)
        _report(engine, "WARNING", message)
    _write_image(engine, width, height, result.passes, result.combined, result.diagnostics)
    stats = result.stats
    line = f"ILV Preview | {method.upper()} | {stats['seconds']:.2f} s | {stats['rays'] / 1e6:.1f} M rays"
    if "records" in stats:
        line += (f" | {stats['records']} records ({stats['records_created']} new) | "
                 f"mean weight {stats['mean_weight']:.2f}")
    engine.update_stats("", line)
    _report(engine, "INFO", line.replace("ILV Preview | ", "rendered " + f"{width}x{height} "))


def _write_black(engine, width, height):
    _write_image(engine, width, height)
