"""The paper's Table 1 on this machine: first and next frames of an orbit for RT, RT + RC and RC + 5D ILV.

    .venv/bin/python benchmarks/orbit_table.py [--scene cornell_box_1] [--resolution 512 512]
        [--frames 40] [--degrees 20] [--rt-frames 3] [--reference-samples 1024] [--out out/orbit_table]

Each method runs ``python -m ilv_engine orbit`` (the viewport's session code) in this process, one
after another; RT re-renders every frame, so it runs only ``--rt-frames`` frames (its next frames
all cost the same). Cycles' 1-sample render time of the same scene and size is measured too (what
the issue compares the ILV frame time with), and the last frame of each method is compared with a
Cycles reference of that view (relMSE, eps 0.01).

Absorbed by ``python -m benchmarks.bench [--quick]`` (see benchmarks/bench/):
every scene, per-frame time and error, Cycles at 1 sample a frame, charts.
This script stays for its single-scene figures.
"""
import argparse
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def cycles_view(scene_name, resolution, camera, samples, out_path):
    """Cycles render of ``scene_name`` seen from ``camera`` (a scene.Camera with the scene camera's projection)."""
    from benchmarks.bench.common import set_camera  # noqa: PLC0415
    from ilv_engine.blender.reference import render_cycles  # noqa: PLC0415
    from ilv_engine.blender.scenes import load_scene  # noqa: PLC0415

    scene = load_scene(scene_name, resolution)
    set_camera(scene, camera)
    return render_cycles(scene, out_path, samples=samples)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", default="cornell_box_1")
    p.add_argument("--resolution", type=int, nargs=2, default=(512, 512))
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--degrees", type=float, default=20.0)
    p.add_argument("--rt-frames", type=int, default=3)
    p.add_argument("--reference-samples", type=int, default=1024)
    p.add_argument("--out", default=os.path.join(ROOT, "out", "orbit_table"))
    args = p.parse_args()
    import bpy  # noqa: F401, PLC0415

    from ilv_engine.blender.export import export_scene  # noqa: PLC0415
    from ilv_engine.blender.scenes import load_scene  # noqa: PLC0415
    from ilv_engine.cli import main as cli  # noqa: PLC0415
    from ilv_engine.imageio import read_rgb  # noqa: PLC0415
    from ilv_engine.metrics import relmse  # noqa: PLC0415
    from ilv_engine.blender.reference import render_cycles  # noqa: PLC0415
    from ilv_engine.camera import orbit_cameras  # noqa: PLC0415

    os.makedirs(args.out, exist_ok=True)
    w, h = args.resolution
    res = {}
    for method in ("rt", "rc", "ilv"):
        frames = args.rt_frames if method == "rt" else args.frames
        degrees = args.degrees * (frames - 1) / max(args.frames - 1, 1)  # the same angular step
        folder = os.path.join(args.out, method)
        js = os.path.join(args.out, f"{method}.json")
        cli(["orbit", args.scene, "--method", method, "--frames", str(frames), "--degrees", str(degrees),
             "--resolution", str(w), str(h), "--out", folder, "--json", js])
        with open(js) as f:
            res[method] = json.load(f)
    # Cycles: 1 sample, whole operator call, same scene and size
    scene = load_scene(args.scene, (w, h))
    t0 = time.perf_counter()
    render_cycles(scene, os.path.join(args.out, "cycles_1spp.exr"), samples=1)
    cycles_1spp = time.perf_counter() - t0
    # the last view of the full orbit, against Cycles
    scene = load_scene(args.scene, (w, h))
    model = export_scene(bpy.context.evaluated_depsgraph_get())
    last_cam = orbit_cameras(model.camera, model, args.frames, args.degrees)[-1]
    ref_path = os.path.join(args.out, f"cycles_last_view_{args.reference_samples}spp.exr")
    if not os.path.exists(ref_path):
        cycles_view(args.scene, (w, h), last_cam, args.reference_samples, ref_path)
    ref = read_rgb(ref_path)
    rows = []
    for method, r in res.items():
        n = len(r["frames"])
        last = read_rgb(os.path.join(args.out, method, f"frame_{n - 1:04d}.exr"))
        err = relmse(last, ref) if method != "rt" else None
        rows.append({"method": method, "first_ms": r["first_ms"], "next_median_ms": r["median_ms_after_first"],
                     "frames": n, "last_frame_relmse": err})
    rt_next = res["rt"]["median_ms_after_first"]
    rc_next = res["rc"]["median_ms_after_first"]
    ilv_next = res["ilv"]["median_ms_after_first"]
    summary = {"scene": args.scene, "resolution": [w, h], "degrees": args.degrees, "frames": args.frames,
               "cycles_1spp_seconds": cycles_1spp, "rows": rows,
               "ilv_over_cycles_1spp": ilv_next / 1000 / cycles_1spp,
               "rt_over_ilv_next": rt_next / ilv_next, "rc_over_ilv_next": rc_next / ilv_next}
    with open(os.path.join(args.out, "table.json"), "w") as f:
        json.dump(summary, f, indent=2)
    print(f"\n{args.scene} {w}x{h}, {args.degrees} degrees in {args.frames} frames")
    print("| method | first frame | next frames (median) | last frame relMSE vs Cycles |")
    print("|---|---|---|---|")
    for r in rows:
        e = "" if r["last_frame_relmse"] is None else f"{r['last_frame_relmse']:.4f}"
        print(f"| {r['method']} | {r['first_ms'] / 1000:.2f} s | {r['next_median_ms']:.0f} ms | {e} |")
    print(f"Cycles 1 sample: {cycles_1spp:.2f} s; ILV next / Cycles 1 spp = {summary['ilv_over_cycles_1spp']:.2f}; "
          f"RT / ILV = {summary['rt_over_ilv_next']:.1f}x; RC / ILV = {summary['rc_over_ilv_next']:.1f}x")


if __name__ == "__main__":
    main()
