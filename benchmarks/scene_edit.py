"""An object edit in the viewport: keeping the light it cannot reach against rebuilding every cache.

    .venv/bin/python benchmarks/scene_edit.py [--scene cornell_box_1] [--object "Short Block"]
        [--move 0.5 0 0] [--resolution 128] [--frames-before 60] [--frames-after 64] [--method ilv]

The viewport's session (progressive, the Rendered view's record budget) refines the scene camera's
view for ``--frames-before`` frames; then the object is moved by ``--move`` (metres, world axes)
in the scene model, as a re-export after a transform edit would give, and handed over once with
``update_scene`` (keep what the edit cannot reach, ``ilv_engine/edits.py``) and once with
``set_scene`` (rebuild everything). After 1, 2, 4, ... frames each image is compared with a
reference of the edited scene: the ray tracer at 16 samples a pixel and a 16 x 32 gather (relMSE,
eps 0.01). Prints one line per mode.
"""
import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", default="cornell_box_1")
    p.add_argument("--object", default="Short Block")
    p.add_argument("--move", type=float, nargs=3, default=(0.5, 0.0, 0.0))
    p.add_argument("--resolution", type=int, default=128)
    p.add_argument("--frames-before", type=int, default=60)
    p.add_argument("--frames-after", type=int, default=64)
    p.add_argument("--method", default="ilv", choices=("rc", "ilv"))
    args = p.parse_args()
    import bpy  # noqa: PLC0415

    from ilv_engine.blender.scenes import load_scene  # noqa: PLC0415
    from ilv_engine.cli import ilv_settings_for, settings_for  # noqa: PLC0415
    from ilv_engine.blender.export import export_scene  # noqa: PLC0415
    from ilv_engine.integrator import RenderContext  # noqa: PLC0415
    from ilv_engine.methods import render  # noqa: PLC0415
    from ilv_engine.metrics import relmse  # noqa: PLC0415
    from ilv_engine.session import ViewportSession  # noqa: PLC0415
    from ilv_engine.blender.viewport import VIEWPORT_RECORDS_PER_FRAME  # noqa: PLC0415

    res = (args.resolution, args.resolution)
    scene = load_scene(args.scene, res)
    st, ilv = settings_for(scene, argparse.Namespace()), ilv_settings_for(scene, argparse.Namespace())
    model = export_scene(bpy.context.evaluated_depsgraph_get())
    if args.object not in model.object_names:
        sys.exit(f"no object {args.object!r} in {args.scene} (objects: {', '.join(model.object_names)})")
    edited = export_scene(bpy.context.evaluated_depsgraph_get())
    k = edited.object_names.index(args.object)
    edited.triangles = edited.triangles.copy()
    edited.triangles[edited.object_index == k] += np.asarray(args.move, np.float32)
    cam = model.camera
    t = time.perf_counter()
    ref, _ = render(RenderContext.build(edited), cam, st.with_(pixel_samples=16, gather_m=16, gather_n=32), "rt")
    print(f"reference of the edited scene: {time.perf_counter() - t:.0f} s", flush=True)
    checks = [k for k in (1, 2, 4, 8, 16, 32, 64, 128, 256) if k <= args.frames_after]
    for mode in ("keep", "rebuild"):
        s = ViewportSession(model, st, args.method, ilv, fraction=0.08, seed=1, progressive=True,
                            records_per_frame=VIEWPORT_RECORDS_PER_FRAME)
        for _ in range(args.frames_before):
            s.step(cam)
        t = time.perf_counter()
        if mode == "keep":
            edit = s.update_scene(edited)
            info = (f"{edit.reason}: kept {edit.points_kept} of {edit.points_kept + edit.points_dropped} points, "
                    f"dropped {edit.records_dropped} of {len(s.cache) if s.cache is not None else 0} records")
        else:
            s.set_scene(edited)
            info = "every point and record dropped"
        update_ms = 1000 * (time.perf_counter() - t)
        errs, ms = [], []
        for f in range(1, args.frames_after + 1):
            r = s.step(cam)
            ms.append(r.stats["ms"])
            if f in checks:
                errs.append(f"{f}: {relmse(r.image, ref.combined):.4f}")
        s.close()
        print(f"{args.scene} {args.method} {args.resolution}^2, move {args.object} by {tuple(args.move)}, {mode}: "
              f"update {update_ms:.0f} ms ({info}); median frame {np.median(ms):.0f} ms; relMSE after frames "
              + ", ".join(errs), flush=True)


if __name__ == "__main__":
    main()
