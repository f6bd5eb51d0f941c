"""Opening a scene in the running ``bpy``: a ``.blend``, a sample-scene builder ``.py`` or a sample-scene name.

Shared by the command line (``cli``) and the development scripts (``benchmarks/``, ``gui_harness/``).
"""
from __future__ import annotations

import importlib.util
import os
import sys

# The repository root: sample-scene names resolve to its ``sample_scenes/`` folder (a development checkout;
# the extension zip leaves that folder out, so there only files work). Nothing is written under it.
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def scene_name(spec):
    """The short name of a scene spec: ``sample_scenes/cornell_box_1.py`` -> ``cornell_box_1``."""
    return os.path.splitext(os.path.basename(spec))[0]


def load_scene(spec, resolution=None):
    """Open SCENE in the running bpy and return the ``bpy.types.Scene`` (resolution overridden if given)."""
    import bpy  # noqa: PLC0415

    path = spec
    if not os.path.exists(path) and not path.endswith((".blend", ".py")):
        if ROOT not in sys.path:
            sys.path.insert(0, ROOT)
        from sample_scenes import SCENES, module_file  # noqa: PLC0415

        if spec not in SCENES:
            raise SystemExit(f"unknown scene {spec!r}: not a file and not one of {', '.join(SCENES)}")
        path = module_file(spec)
    if path.endswith(".blend"):
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(path))
        scene = bpy.context.scene
    elif path.endswith(".py"):
        name = "ilv_scene_" + scene_name(path)
        mod_spec = importlib.util.spec_from_file_location(name, os.path.abspath(path))
        module = importlib.util.module_from_spec(mod_spec)
        mod_spec.loader.exec_module(module)
        kwargs = {"resolution": tuple(resolution)} if resolution else {}
        scene = module.build(**kwargs)
    else:
        raise SystemExit(f"{spec}: expected a .blend, a builder .py or a sample-scene name")
    if resolution:
        scene.render.resolution_x, scene.render.resolution_y = int(resolution[0]), int(resolution[1])
        scene.render.resolution_percentage = 100
    return scene
