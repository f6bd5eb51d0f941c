"""The render cache's display filter (or its surface filter) on and off: the last frame of an orbit against Cycles.

    .venv/bin/python benchmarks/display_filter.py [--scene cornell_box_1] [--resolution 512]
        [--frames 40] [--degrees 20] [--method ilv] [--reference-samples 1024]
        [--switch display_filter | surface_filter] [--budget-ms MS --progressive]

Runs the same orbit (``orbit_cameras``, the ``orbit`` command's session code, the same seed) once
with ``ViewportSession.display_filter`` (or ``--switch surface_filter``: ``surface_filter``) off and
once on, and prints each last frame's relMSE (eps 0.01) against a Cycles render of that view, the
error of the top 1 % of pixels and the mean ratio. ``--budget-ms`` and ``--progressive`` make the
session as the viewport makes it (a frame budget, the progressive start and its records a frame).
The reference is cached in out/display_filter/.
"""
import argparse
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--scene", default="cornell_box_1")
    p.add_argument("--resolution", type=int, default=512)
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--degrees", type=float, default=20.0)
    p.add_argument("--method", default="ilv", choices=("rc", "ilv"))
    p.add_argument("--reference-samples", type=int, default=1024)
    p.add_argument("--out", default=os.path.join(ROOT, "out", "display_filter"))
    p.add_argument("--switch", default="display_filter", choices=("display_filter", "surface_filter"))
    p.add_argument("--budget-ms", type=float, default=None)
    p.add_argument("--progressive", action="store_true")
    args = p.parse_args()
    import bpy  # noqa: PLC0415

    from ilv_engine.blender.scenes import load_scene  # noqa: PLC0415
    from ilv_engine.cli import ilv_settings_for, settings_for  # noqa: PLC0415
    from ilv_engine.blender.export import export_scene  # noqa: PLC0415
    from ilv_engine.imageio import read_rgb  # noqa: PLC0415
    from ilv_engine.camera import orbit_cameras  # noqa: PLC0415
    from ilv_engine.session import ViewportSession  # noqa: PLC0415
    from orbit_table import cycles_view  # noqa: PLC0415
    from ilv_engine.blender.viewport import VIEWPORT_RECORDS_PER_FRAME  # noqa: PLC0415

    os.makedirs(args.out, exist_ok=True)
    res = (args.resolution, args.resolution)
    scene = load_scene(args.scene, res)
    st, ilv = settings_for(scene, argparse.Namespace()), ilv_settings_for(scene, argparse.Namespace())
    model = export_scene(bpy.context.evaluated_depsgraph_get())
    cams = orbit_cameras(model.camera, model, args.frames, args.degrees)
    ref_path = os.path.join(args.out, f"{args.scene}_{args.resolution}_{args.frames}_{args.degrees:g}_"
                                      f"{args.reference_samples}spp.exr")
    if not os.path.exists(ref_path):
        cycles_view(args.scene, res, cams[-1], args.reference_samples, ref_path)
    ref = read_rgb(ref_path)
    for on in (False, True):
        s = ViewportSession(model, st, args.method, ilv, fraction=0.08, seed=0, budget_ms=args.budget_ms,
                            progressive=args.progressive,
                            records_per_frame=VIEWPORT_RECORDS_PER_FRAME if args.progressive else None)
        setattr(s, args.switch, on)
        ms = []
        for cam in cams:
            r = s.step(cam)
            ms.append(r.stats["ms"])
        s.close()
        e = ((r.image - ref) ** 2 / (ref ** 2 + 0.01)).mean(axis=2).ravel()
        top = np.sort(e)[::-1][: len(e) // 100].sum() / e.sum()
        print(f"{args.scene} {args.method} {args.resolution}^2, {args.switch.replace('_', ' ')} "
              f"{'on ' if on else 'off'}: last frame "
              f"relMSE {e.mean():.4f} (top 1 % of pixels: {100 * top:.0f} % of it), mean ratio "
              f"{r.image.mean() / ref.mean():.4f}, next frames median {np.median(ms[1:]):.0f} ms", flush=True)


if __name__ == "__main__":
    main()
