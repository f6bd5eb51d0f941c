"""Diagnostic, runs inside the root's Blender without a window: the viewport replay of headless_view.py with
the *installed* extension's modules (Blender 4.3's Python 3.13, Debian's numpy), to tell the cost of the
window (UI redraws competing for the CPU) from the cost of the Python build.

    blender -b SCENE.blend --python replay_in_blender.py -- FINAL.json OUT.npy [STEPS]
"""
import importlib
import json
import sys
import time

import bpy
import numpy as np

argv = sys.argv[sys.argv.index("--") + 1:]
final_json, out = argv[0], argv[1]
steps = int(argv[2]) if len(argv) > 2 else 200
mod = next(n for n in sys.modules if n.startswith("bl_ext.") and n.endswith(".ilv_engine.blender.viewport"))
glue = mod.rsplit(".", 1)[0]        # ...ilv_engine.blender (bpy)
core = glue.rsplit(".", 1)[0]       # ...ilv_engine (no bpy)
session_mod = importlib.import_module(core + ".session")
export_mod = importlib.import_module(glue + ".export")
props_mod = importlib.import_module(glue + ".properties")
cam = json.load(open(final_json))["camera"]
props = bpy.context.scene.ilv_preview
st, ilv = props_mod.settings_from_properties(props), props_mod.ilv_settings_from_properties(props)
model = export_mod.export_scene(bpy.context.evaluated_depsgraph_get(), camera=False)
camera = export_mod.camera_from_view(cam["view_matrix"], cam["projection_matrix"], cam["width"], cam["height"],
                                     not cam["is_ortho"])  # the worker's camera: in the model's coordinates
t0 = time.perf_counter()
session = session_mod.ViewportSession(model, st, "ilv", ilv)
res = session.step(camera)
first = time.perf_counter() - t0
t1 = time.perf_counter()
for _ in range(steps):
    res = session.step(camera)
np.save(out, np.asarray(res.image, np.float32))
print("ILV-HARNESS-REPLAY " + json.dumps({"first_s": first, "steps": steps,
                                           "ms_per_step": 1000 * (time.perf_counter() - t1) / max(steps, 1),
                                           "python": sys.version.split()[0], "numpy": np.__version__}))
