"""Everything that imports ``bpy``: the Blender glue around the core (the folders above it never do).

* ``engine``: the thin ``RenderEngine``, forwarding to ``final_render`` (F12, ``blender -b``)
  and ``viewport`` (Rendered mode; its worker thread is the core's ``worker``);
* ``export``: depsgraph -> ``scene.SceneModel``; ``draw``: the viewport's float texture;
* ``properties`` (``Scene.ilv_preview`` -> the core's settings), ``ui`` (panels), ``compat``
  (differences between Blender versions), ``reference`` (Cycles renders for comparisons).

``register`` / ``unregister`` also own the lifetimes: numba's on-disk cache goes to the
extension's user directory, the last F12 cache is freed on file load and on unregister,
and unregister stops the viewport workers, the redraw timer and the thread pools.
"""
from __future__ import annotations

import logging

log = logging.getLogger("ilv_preview")


def _cache_dir(package):
    """The extension's user directory (writable even when the extension is installed read-only)."""
    import bpy  # noqa: PLC0415

    try:
        return bpy.utils.extension_path_user(package, path="numba_cache", create=True)
    except (ValueError, AttributeError, OSError) as exc:  # not installed as an extension (tests, scripts)
        log.debug("ILV Preview: no extension user directory for %s (%s)", package, exc)
        return None


def _on_load_pre(*_args):
    from . import final_render  # noqa: PLC0415

    final_render.free_last_cache()  # nothing keeps a closed file's BVH alive


def register(package=None):
    import bpy  # noqa: PLC0415

    from .. import jit  # noqa: PLC0415
    from . import engine, properties, ui  # noqa: PLC0415

    if package:
        jit.set_cache_dir(_cache_dir(package))
    properties.register()
    engine.register()
    ui.register()
    if _on_load_pre not in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.append(bpy.app.handlers.persistent(_on_load_pre))


def unregister():
    import bpy  # noqa: PLC0415

    from .. import jit, tracer, worker  # noqa: PLC0415
    from . import engine, final_render, properties, ui  # noqa: PLC0415

    if _on_load_pre in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_on_load_pre)
    worker.stop_all()
    final_render.free_last_cache()
    jit.shutdown()
    tracer.shutdown()
    ui.unregister()
    engine.unregister()
    properties.unregister()
