"""F12 accuracy of the RT against Cycles on the sample scenes (the foundation issue's figures).

    .venv/bin/python benchmarks/accuracy.py [--resolution 512 512] [--scenes ...] [--out out/accuracy]

Each scene: a cached Cycles reference (CPU, no denoising, no adaptive sampling), then
``python -m ilv_engine accuracy`` with the RT settings below, one process per scene.
Prints a table (relMSE with eps 0.01, HDR-FLIP, mean radiance ratio, seconds) and writes
one JSON per scene.

Absorbed by ``python -m benchmarks.bench [--quick]`` (see benchmarks/bench/):
error against time for the RT, the ILV and Cycles (with and without OIDN), charts.
This script stays for its single-scene figures.
"""
import argparse
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# scene -> (reference samples, RT flags)
PLAN = {
    "cornell_box_1": (2048, ["--samples", "16", "--gather", "32", "32", "--light-samples", "16"]),
    "cornell_box_2": (1024, ["--samples", "16", "--gather", "16", "32", "--light-samples", "4"]),
    "sphere_flake_1": (1024, ["--samples", "16", "--gather", "16", "32", "--light-samples", "4"]),
    "sphere_flake_3": (1024, ["--samples", "16", "--gather", "16", "32", "--light-samples", "4"]),
}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--resolution", type=int, nargs=2, default=(512, 512))
    p.add_argument("--scenes", nargs="*", default=list(PLAN))
    p.add_argument("--out", default=os.path.join(ROOT, "out", "accuracy"))
    args = p.parse_args()
    os.makedirs(args.out, exist_ok=True)
    rows = []
    for scene in args.scenes:
        spp, flags = PLAN[scene]
        w, h = args.resolution
        path = os.path.join(args.out, f"{scene}_{w}x{h}.json")
        cmd = [sys.executable, "-m", "ilv_engine", "accuracy", scene, "--resolution", str(w), str(h),
               "--reference-samples", str(spp), "--out", os.path.join(args.out, f"{scene}_rt_{w}x{h}.exr"),
               "--json", path] + flags
        print("$", " ".join(cmd[1:]), flush=True)
        subprocess.run(cmd, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
        with open(path) as f:
            rows.append(json.load(f))
    print("\n| scene | RT settings | RT seconds | Cycles spp (seconds) | relMSE (eps 0.01) | HDR-FLIP | mean / Cycles |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        st = r["settings"]
        cfg = f"{st['pixel_samples']} spp, {st['gather_m']}x{st['gather_n']} cells, {st['light_samples']} light"
        ref = r["reference"]
        print(f"| {r['scene']} | {cfg} | {r['seconds']:.1f} | {ref['samples']} ({ref['seconds']:.0f}) | "
              f"{r['relmse']:.4f} | {r.get('flip', float('nan')):.3f} | {r['mean_ratio']:.4f} |")


if __name__ == "__main__":
    main()
