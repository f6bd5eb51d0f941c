"""Render the GUI's converged viewport view headless (the host's .venv: bpy 5.0.1 as a module).

    .venv/bin/python gui_harness/headless_view.py SCENE.blend FINAL.json OUT.npy [--seed S] [--steps N]

FINAL.json is the ``final`` record the GUI script wrote (the camera the viewport
engine rendered its last image for). The view is replayed through the project's
own ``ViewportSession`` with the settings the viewport uses (the scene's ILV
Preview properties are the defaults here, as in the .blend): the first frame
shades every pixel, then N still frames refine it, as the viewport worker does
until it reports "converged" (16 / fraction frames, 200 at the default 8 %). With ``--budget-ms``
(the window's Time per Frame budget) the session is made as the viewport makes it: progressive, with
the viewport's records a frame and that budget.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main():
    p = argparse.ArgumentParser()
    p.add_argument("blend")
    p.add_argument("final_json")
    p.add_argument("out")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=None, help="still frames after the first (default 16 / fraction)")
    p.add_argument("--method", default="ilv")
    p.add_argument("--budget-ms", type=float, default=None,
                   help="the window's Frame Time budget: replayed as the viewport makes its session "
                        "(progressive, VIEWPORT_RECORDS_PER_FRAME records a frame, this budget)")
    args = p.parse_args()

    import bpy  # noqa: F401,PLC0415
    import numpy as np  # noqa: PLC0415

    sys.path.insert(0, ROOT)
    from ilv_engine.cli import ilv_settings_for, load_scene, settings_for  # noqa: PLC0415
    from ilv_engine.blender.export import camera_from_view, export_scene  # noqa: PLC0415
    from ilv_engine.session import ViewportSession  # noqa: PLC0415

    with open(args.final_json) as f:
        final = json.load(f)
    cam = final["camera"]
    scene = load_scene(args.blend)
    ns = argparse.Namespace()
    st = settings_for(scene, ns)
    ilv = ilv_settings_for(scene, ns)
    model = export_scene(bpy.context.evaluated_depsgraph_get(), camera=False)
    camera = camera_from_view(cam["view_matrix"], cam["projection_matrix"], cam["width"], cam["height"],
                              not cam["is_ortho"])  # the worker's camera: in the model's coordinates already
    fraction = 0.08
    steps = args.steps if args.steps is not None else int(16 / fraction)
    if args.budget_ms:
        from ilv_engine.blender.viewport import VIEWPORT_RECORDS_PER_FRAME  # noqa: PLC0415

        session = ViewportSession(model, st, args.method, ilv, fraction=fraction, budget_ms=args.budget_ms,
                                  seed=args.seed, progressive=True, records_per_frame=VIEWPORT_RECORDS_PER_FRAME)
    else:
        session = ViewportSession(model, st, args.method, ilv, fraction=fraction, seed=args.seed)
    t0 = time.perf_counter()
    res = session.step(camera)
    first = time.perf_counter() - t0
    for _ in range(steps):
        res = session.step(camera)
    np.save(args.out, np.asarray(res.image, np.float32))
    print(json.dumps({"seconds": time.perf_counter() - t0, "first_s": first, "steps": steps + 1,
                      "width": camera.width, "height": camera.height, "seed": args.seed,
                      "mean": float(np.mean(res.image)), "settings": st.as_dict()}))


if __name__ == "__main__":
    main()
