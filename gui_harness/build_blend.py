"""Runs inside the root's Blender: build one sample scene's .blend with that Blender (a 5.0 file does not open in 4.3).

    blender -b --python build_blend.py -- NAME OUT.blend W H [SRC_DIR]

SRC_DIR holds the ``sample_scenes`` package (default: this file's folder's parent's
``src``). The output format is set to 32-bit float OpenEXR (ZIP), so that
``blender -b OUT.blend -E ILV_PREVIEW -o X -F OPEN_EXR -f 1`` writes a linear file
that ilv_engine.imageio reads.
"""
import os
import sys

import bpy

argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
name, out, w, h = argv[0], argv[1], int(argv[2]), int(argv[3])
src = argv[4] if len(argv) > 4 else os.path.join(os.path.dirname(os.path.abspath(__file__)), "src")
sys.path.insert(0, src)

import sample_scenes  # noqa: E402

scene = sample_scenes.build(name, resolution=(w, h))
im = scene.render.image_settings
im.file_format = "OPEN_EXR"
im.color_depth = "32"
im.exr_codec = "ZIP"
scene.render.use_file_extension = True
os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(out), compress=False)
print(f"ILV-HARNESS saved {out} with Blender {bpy.app.version_string}: {len(scene.objects)} objects, {w}x{h}")
