"""F12 speed at equal accuracy: the ILV cache against the paper's RT, measured in one run.

    .venv/bin/python benchmarks/ilv_vs_rt.py [--scenes cornell_box_1 ...] [--resolution 512 512]
                                             [--reference-samples 2048] [--out out/ilv_vs_rt]

For each scene: a cached Cycles reference; the RT at a ladder of hemisphere
resolutions (16 pixel samples, 4 light samples: relMSE against time); the ILV
method at its benchmark settings. The RT time needed for the ILV's relMSE is read
off the RT ladder by log-log interpolation (extrapolated from the two best RT points
when the ILV is more accurate than all of them, and said so). Everything runs in
this process one render after another, so the times are comparable.

Absorbed by ``python -m benchmarks.bench [--quick]`` (see benchmarks/bench/):
the whole RT and ILV ladders beside Cycles at 1..1024 samples, charts.
This script stays for its single-scene figures.
"""
import argparse
import json
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

RT_LADDER = [(8, 16), (16, 32), (32, 32)]
RT_SETTINGS = {"pixel_samples": 16, "light_samples": 4}
ILV_SETTINGS = {"pixel_samples": 8, "light_samples": 8}
ILV_CACHE = {"gather_m": 32, "gather_n": 64, "min_radius_pixels": 4.0}


def rt_time_for(relmse, ladder):
    """RT seconds at a relMSE by log-log interpolation over the ladder; (seconds, extrapolated)."""
    pts = sorted(((r["relmse"], r["seconds"]) for r in ladder), reverse=True)
    e = np.log([p[0] for p in pts])
    t = np.log([p[1] for p in pts])
    x = np.log(relmse)
    if x >= e[0]:
        return float(np.exp(t[0])), False
    for i in range(len(pts) - 1):
        if e[i] >= x >= e[i + 1]:
            f = (x - e[i]) / (e[i + 1] - e[i])
            return float(np.exp(t[i] + f * (t[i + 1] - t[i]))), False
    slope = (t[-1] - t[-2]) / (e[-1] - e[-2])
    return float(np.exp(t[-1] + slope * (x - e[-1]))), True


def bench_scene(name, resolution, ref_samples):
    import bpy  # noqa: PLC0415

    from ilv_engine.blender.export import export_scene  # noqa: PLC0415
    from ilv_engine.blender.scenes import load_scene  # noqa: PLC0415
    from ilv_engine.ilv import ILVSettings  # noqa: PLC0415
    from ilv_engine.integrator import RenderContext  # noqa: PLC0415
    from ilv_engine.methods import render  # noqa: PLC0415
    from ilv_engine.metrics import hdr_flip, relmse  # noqa: PLC0415
    from ilv_engine.blender.reference import cached_reference  # noqa: PLC0415
    from ilv_engine.settings import RenderSettings  # noqa: PLC0415

    ref, ref_stats = cached_reference(name, resolution, ref_samples, load_scene)
    load_scene(name, resolution)
    model = export_scene(bpy.context.evaluated_depsgraph_get())
    rows = []

    def run(method, st, ilv=None):
        ctx = RenderContext.build(model)
        t0 = time.perf_counter()
        result, _ = render(ctx, model.camera, st, method, ilv_settings=ilv)
        seconds = time.perf_counter() - t0
        img = result.combined
        row = {"method": method, "seconds": seconds, "relmse": relmse(img, ref), "flip": hdr_flip(img, ref),
               "mean_ratio": float(img.mean() / ref.mean()), "pixel_samples": st.pixel_samples,
               "light_samples": st.light_samples}
        for key in ("records", "records_created", "mean_weight", "gather_rays"):
            if key in result.stats:
                row[key] = result.stats[key]
        return row

    for m, n in RT_LADDER:
        row = run("rt", RenderSettings(gather_m=m, gather_n=n, **RT_SETTINGS))
        row["gather"] = [m, n]
        rows.append(row)
        print(f"  {name} rt {m}x{n}: {row['seconds']:.1f} s relMSE {row['relmse']:.5f}", flush=True)
    ilv = run("ilv", RenderSettings(**ILV_SETTINGS), ILVSettings(**ILV_CACHE))
    ilv["gather"] = [ILV_CACHE["gather_m"], ILV_CACHE["gather_n"]]
    print(f"  {name} ilv: {ilv['seconds']:.1f} s relMSE {ilv['relmse']:.5f} records {ilv['records']}", flush=True)
    t_rt, extrapolated = rt_time_for(ilv["relmse"], [r for r in rows if r["method"] == "rt"])
    rows.append(ilv)
    return {"scene": name, "resolution": list(resolution), "reference_samples": ref_samples,
            "reference_seconds": ref_stats.get("seconds"), "runs": rows,
            "rt_seconds_at_ilv_relmse": t_rt, "rt_time_extrapolated": extrapolated,
            "ilv_over_rt_time": ilv["seconds"] / t_rt}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", nargs="*", default=["cornell_box_1"])
    p.add_argument("--resolution", type=int, nargs=2, default=(512, 512))
    p.add_argument("--reference-samples", type=int, default=2048)
    p.add_argument("--out", default=os.path.join(ROOT, "out", "ilv_vs_rt"))
    args = p.parse_args()
    os.makedirs(args.out, exist_ok=True)
    results = []
    for name in args.scenes:
        r = bench_scene(name, tuple(args.resolution), args.reference_samples)
        results.append(r)
        with open(os.path.join(args.out, f"{name}_{args.resolution[0]}x{args.resolution[1]}.json"), "w") as f:
            json.dump(r, f, indent=2)
    print("\n| scene | size | method | cells | seconds | relMSE (eps 0.01) | HDR-FLIP | mean / Cycles | records |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in results:
        for row in r["runs"]:
            cells = "x".join(map(str, row["gather"])) + (" per record" if row["method"] == "ilv" else " per pixel")
            print(f"| {r['scene']} | {r['resolution'][0]} | {row['method']} | {cells} | {row['seconds']:.1f} | "
                  f"{row['relmse']:.5f} | {row['flip']:.3f} | {row['mean_ratio']:.4f} | {row.get('records', '')} |")
    print()
    for r in results:
        ex = " (RT extrapolated beyond its best point)" if r["rt_time_extrapolated"] else ""
        print(f"{r['scene']}: RT needs {r['rt_seconds_at_ilv_relmse']:.0f} s for the ILV's relMSE; "
              f"ILV / RT time = {r['ilv_over_rt_time']:.3f}{ex}")


if __name__ == "__main__":
    main()
