"""Lifetimes owned by the add-on's register / unregister: nothing outlives a closed file or the add-on."""
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_opening_a_file_frees_the_last_f12_cache(addon, factory):
    import sys as _sys

    final_render = _sys.modules[addon.__name__ + ".ilv_engine.blender.final_render"]
    final_render._LAST_CACHE["cache"] = object()  # a cache holding the closed file's BVH
    factory.ops.wm.read_factory_settings(use_empty=True)  # load_pre runs
    assert final_render._LAST_CACHE["cache"] is None


_UNREGISTER = r"""
import importlib.util, os, sys, threading, time
import bpy
import numpy as np
root = sys.argv[1]
spec = importlib.util.spec_from_file_location("ilv_addon", os.path.join(root, "__init__.py"),
                                              submodule_search_locations=[root])
addon = importlib.util.module_from_spec(spec)
sys.modules["ilv_addon"] = addon
spec.loader.exec_module(addon)
addon.register()
final_render = sys.modules["ilv_addon.ilv_engine.blender.final_render"]
from ilv_addon.ilv_engine import jit, tracer
from ilv_addon.ilv_engine.worker import ViewportWorker
worker = ViewportWorker(lambda scene: None)
jit.in_parallel(lambda: 1, lambda: 2)
tri = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], np.float32)
t = tracer.Tracer(tri, threads=2)
o = np.tile(np.array([[0.2, 0.2, 1.0]], np.float32), (20000, 1))
d = np.tile(np.array([[0, 0, -1.0]], np.float32), (20000, 1))
t.intersect(o, d)
final_render._LAST_CACHE["cache"] = object()
before = sorted(th.name for th in threading.enumerate() if th.name.startswith("ilv"))
handlers = len(bpy.app.handlers.load_pre)
addon.unregister()
time.sleep(0.2)
after = sorted(th.name for th in threading.enumerate() if th.name.startswith("ilv"))
import json
print("RESULT " + json.dumps([before, after, final_render._LAST_CACHE["cache"] is None,
                              handlers - len(bpy.app.handlers.load_pre), hasattr(bpy.types.Scene, "ilv_preview")]))
"""


def test_unregister_stops_every_thread_and_frees_the_caches():
    res = subprocess.run([sys.executable, "-c", _UNREGISTER, ROOT], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    line = next(l for l in res.stdout.splitlines() if l.startswith("RESULT"))
    import json

    before, after, freed, handlers_removed, props = json.loads(line[len("RESULT "):])
    assert "ilv-viewport" in before and any(n.startswith("ilv-kernel") for n in before) \
        and any(n.startswith("ilv-trace") for n in before)
    assert after == [], after
    assert freed and handlers_removed == 1 and props is False
