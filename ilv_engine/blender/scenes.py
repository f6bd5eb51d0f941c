"""Opening a scene in the running ``bpy``: a ``.blend``, a sample-scene builder ``.py`` or a sample-scene name.

Shared by the command line (``cli``) and the development scripts (``benchmarks/``, ``gui_harness/``).
A scene that cannot be opened (no such file, not a .blend, a truncated .blend, a builder that fails)
raises :class:`SceneError` with a one-line message that names the file and Blender's reason.
"""
from __future__ import annotations

import importlib.util
import os
import sys

# The repository root: sample-scene names resolve to its ``sample_scenes/`` folder (a development checkout;
# the extension zip leaves that folder out, so there only files work). Nothing is written under it.
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


class SceneError(ValueError):
    """A scene spec that names no scene that can be opened; the message is one line."""


def scene_name(spec):
    """The short name of a scene spec: ``sample_scenes/cornell_box_1.py`` -> ``cornell_box_1``."""
    return os.path.splitext(os.path.basename(spec))[0]


def scene_path(spec):
    """The file a scene spec names: the spec itself, or the builder of a sample-scene name."""
    if os.path.exists(spec) or spec.endswith((".blend", ".py")):
        if not os.path.exists(spec):
            raise SceneError(f"{spec}: no such file")
        if os.path.isdir(spec):
            raise SceneError(f"{spec}: is a folder, not a .blend or a builder .py")
        if not spec.endswith((".blend", ".py")):
            raise SceneError(f"{spec}: expected a .blend, a builder .py or a sample-scene name")
        return spec
    if ROOT not in sys.path:
        sys.path.insert(0, ROOT)
    try:
        from sample_scenes import SCENES, module_file  # noqa: PLC0415
    except ImportError:  # the installed extension has no sample scenes
        raise SceneError(f"{spec}: no such file (sample-scene names need a development checkout)") from None
    if spec not in SCENES:
        raise SceneError(f"unknown scene {spec!r}: not a file and not one of {', '.join(SCENES)}")
    return module_file(spec)


def _blender_reason(exc):
    """The first line of a Blender operator error, without its ``Error:`` prefix."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()] or [type(exc).__name__]
    return lines[0].removeprefix("Error:").strip()


def load_scene(spec, resolution=None):
    """Open SCENE in the running bpy and return the ``bpy.types.Scene`` (resolution overridden if given)."""
    import bpy  # noqa: PLC0415

    path = scene_path(spec)
    if path.endswith(".blend"):
        try:
            bpy.ops.wm.open_mainfile(filepath=os.path.abspath(path))
        except RuntimeError as exc:  # missing DNA, not a .blend, from a newer Blender...
            raise SceneError(f"{spec}: Blender cannot open it: {_blender_reason(exc)}") from exc
        scene = bpy.context.scene
    else:
        name = "ilv_scene_" + scene_name(path)
        mod_spec = importlib.util.spec_from_file_location(name, os.path.abspath(path))
        module = importlib.util.module_from_spec(mod_spec)
        try:
            mod_spec.loader.exec_module(module)
        except Exception as exc:
            raise SceneError(f"{spec}: the builder failed to load: {type(exc).__name__}: {exc}") from exc
        if not callable(getattr(module, "build", None)):
            raise SceneError(f"{spec}: a builder .py must define build(resolution=(W, H)) returning the scene")
        kwargs = {"resolution": tuple(resolution)} if resolution else {}
        scene = module.build(**kwargs)
    if resolution:
        scene.render.resolution_x, scene.render.resolution_y = int(resolution[0]), int(resolution[1])
        scene.render.resolution_percentage = 100
    return scene
