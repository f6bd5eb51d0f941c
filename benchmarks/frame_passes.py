"""Where a viewport frame's time goes: each render-cache pass timed over an orbit, as the viewport runs it.

    .venv/bin/python benchmarks/frame_passes.py [--scene cornell_box_1] [--resolution 512 512] [--budget-ms 33]
        [--frames 40] [--degrees 20] [--still 10] [--json out/frame_passes.json]

The session is made as ``blender/viewport.py`` makes it (progressive, its records a frame, the frame budget) and
steps through ``camera.orbit_cameras`` (20 degrees in 40 frames by default), then ``--still`` frames of the last
view. Each pass the session calls (``session.py``'s names: reproject, primary_gbuffer, keep_visible, fill_holes,
priority_image, choose_samples, _shade, store_samples, range_guide, surface_filter, surface_fill, pixel_filter) is wrapped with a timer; the table gives per frame kind
(first, moving, still) the median milliseconds of each and of the whole frame, and the pixels sampled.
The priority and its sample choice run on the session's pool beside the hole fill: their times overlap it.
"""
import argparse
import json
import os
import sys
import time
from collections import defaultdict

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

PASSES = ("reproject", "primary_gbuffer", "keep_visible", "fill_holes", "priority_image", "choose_samples",
          "store_samples", "range_guide", "surface_filter", "surface_fill", "pixel_filter")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", default="cornell_box_1")
    p.add_argument("--resolution", type=int, nargs=2, default=(512, 512))
    p.add_argument("--budget-ms", type=float, default=33.0)
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--degrees", type=float, default=20.0)
    p.add_argument("--still", type=int, default=10)
    p.add_argument("--json", default="")
    args = p.parse_args(argv)
    import bpy  # noqa: F401, PLC0415
    import numpy as np  # noqa: PLC0415

    from benchmarks.bench.common import export, load  # noqa: PLC0415
    from ilv_engine import session as session_module  # noqa: PLC0415
    from ilv_engine.blender.viewport import VIEWPORT_RECORDS_PER_FRAME  # noqa: PLC0415
    from ilv_engine.camera import orbit_cameras  # noqa: PLC0415
    from ilv_engine.ilv import ILVSettings  # noqa: PLC0415
    from ilv_engine.settings import RenderSettings  # noqa: PLC0415

    from benchmarks.bench.viewport import warm_up  # noqa: PLC0415

    warm_up(print)  # the kernels compiled (or loaded) first: the figures are the steady state's
    load(args.scene, tuple(args.resolution))
    model = export()
    times = defaultdict(float)

    def timed(name, fn):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                times[name] += 1000.0 * (time.perf_counter() - t0)
        return wrapper

    for name in PASSES:
        setattr(session_module, name, timed(name, getattr(session_module, name)))
    session = session_module.ViewportSession(model, RenderSettings(), "ilv", ILVSettings(), budget_ms=args.budget_ms,
                                             seed=0, progressive=True, records_per_frame=VIEWPORT_RECORDS_PER_FRAME)
    session._shade = timed("shade", session._shade)
    cams = orbit_cameras(model.camera, model, args.frames, args.degrees)
    rows = []
    try:
        for k, cam in enumerate(cams + [cams[-1]] * args.still):
            times.clear()
            r = session.step(cam)
            kind = "first" if k == 0 else ("moving" if k < len(cams) else "still")
            rows.append({"kind": kind, "ms": r.stats["ms"], "pixels": r.stats["pixels"], **times})
    finally:
        session.close()
    table = {}
    for kind in ("first", "moving", "still"):
        sel = [r for r in rows if r["kind"] == kind]
        if sel:
            table[kind] = {key: float(np.median([r.get(key, 0.0) for r in sel]))
                           for key in ("ms", "pixels", "shade") + PASSES}
            table[kind]["frames"] = len(sel)
    w, h = args.resolution
    print(f"{args.scene} {w}x{h}, budget {args.budget_ms:g} ms, {args.frames} orbit frames + {args.still} still "
          f"({os.cpu_count()} cores): median ms per frame kind")
    keys = ("ms", "pixels", "shade") + PASSES
    print("kind     " + " ".join(f"{k[:14]:>14}" for k in keys))
    for kind, row in table.items():
        print(f"{kind:8} " + " ".join(f"{row[k]:14.1f}" for k in keys))
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            json.dump({"args": vars(args), "table": table, "frames": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
