"""The bench's driver: the command line, the run of every part, and the output files."""
from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import shutil
import sys
import tempfile
import time

from ilv_engine.blender.scenes import scene_name

from .charts import chart_f12, chart_orbit, chart_scaling, chart_stability, chart_viewport
from .common import ROOT, Log, Memory, bpy_module, check_oidn, check_scenes, reference_frames
from .f12 import bench_f12
from .faults import bench_faults, fault_run, faults_markdown
from .orbit import bench_orbit
from .profiles import ALL_SCENES, DEFAULT_PARTS, PARTS, PROFILES, SCHEMA
from .scaling import bench_scaling, scaling_point, viewport_memory
from .stability import bench_stability
from .summary import stability_markdown, summary_markdown, viewport_markdown
from .table1 import table1_row
from .viewport import bench_viewport


def _profile(args):
    mode = "tiny" if (args.tiny or os.environ.get("ILV_BENCH_TINY") == "1") else ("quick" if args.quick else "full")
    prof = copy.deepcopy(PROFILES[mode])
    prof["parts"] = [p for p in PARTS if p in (args.parts or DEFAULT_PARTS)]
    if args.scenes:
        # every part takes sample names, stress_* names, a .blend or a builder .py (outputs named by the stem); the
        # scaling part's resolution axis and the faults part's viewport runs take the first
        check_scenes(args.scenes)
        # files as absolute paths: the scaling and faults parts' child processes run in the repository root
        specs = [os.path.abspath(x) if os.path.exists(x) else x for x in args.scenes]
        names = [scene_name(x) for x in specs]
        if len(set(names)) < len(names):
            raise SystemExit(f"--scenes names two scenes alike ({', '.join(names)}): the outputs are named by them")
        prof["scenes"] = specs
        for part in ("stability", "viewport"):
            prof[part]["scenes"] = list(specs)
        prof["scaling"]["scene"] = specs[0]
        for run in ("random_views", "resize_storm"):
            prof["faults"][run]["scene"] = specs[0]
    if args.f12_resolution:
        prof["f12"]["resolution"] = args.f12_resolution
    if args.orbit_resolution:
        prof["orbit"]["resolution"] = args.orbit_resolution
    if args.reference_samples:
        prof["f12"]["reference_samples"] = args.reference_samples
        prof["viewport"]["reference_samples"] = args.reference_samples
    if getattr(args, "still_reference_samples", None):
        prof["viewport"]["still_reference_samples"] = args.still_reference_samples
    if getattr(args, "budget_ms", None):
        prof["viewport"]["budgets_ms"] = list(args.budget_ms)
    if getattr(args, "still_s", None):
        prof["viewport"]["still_s"] = args.still_s
    if getattr(args, "reference_every", None):
        prof["viewport"]["reference_every"] = args.reference_every
    if getattr(args, "viewport_resolution", None):
        prof["viewport"]["resolutions"] = [list(args.viewport_resolution)]
    if "table1" in prof["parts"] and "orbit" not in prof["parts"]:
        prof["parts"].insert(prof["parts"].index("table1"), "orbit")
    # JSON-friendly ILV ladder
    prof["f12"]["ilv"] = [list(x) for x in prof["f12"]["ilv"]]
    return mode, prof


def _write_outputs(data, prof, mode, out, t_start, partial):
    """Notes, charts, summary and bench.json of what ``data`` holds (again after every scene)."""
    data["seconds"] = time.perf_counter() - t_start
    data["partial"] = partial
    data["charts"] = []
    notes = data["notes"] = []
    if "f12" in prof["parts"] and prof["f12"]["reference_samples"] < 2048:
        notes.append(f"{mode} mode: the F12 reference has {prof['f12']['reference_samples']} spp (< 2048), so its "
                     "own noise floors the errors of the best images")
    o = prof["orbit"]
    if "orbit" in prof["parts"]:
        notes.append(f"orbit errors only at frames {reference_frames(o['frames'], o['reference_every'])} (every "
                 f"{o['reference_every']} frames and the last), each against a Cycles {o['reference_samples']} spp "
                     "render of that frame's view")
    if "orbit" in prof["parts"] and not o.get("rt_all_frames"):
        notes.append("the orbit's RT (whose frames do not depend on each other) runs frames 0, 1 and the "
                     "reference frames only")
    if "viewport" in prof["parts"]:
        notes.append("viewport part: Cycles' divider is chosen by each call's time less the fixed cost of a bpy "
                     "render call (cycles_timing.fixed_seconds: sync, EXR written and read; with OIDN its set-up), "
                     "which its viewport does not pay a frame; the divided render is upscaled bilinearly; the ILV's "
                     "still clock counts its steps and denoising only, the errors are computed off the clock")
    notes.append("Cycles times are whole bpy.ops.render.render calls (scene sync included), CPU, threads AUTO; "
                 f"the other methods' are the render calls only; {os.cpu_count()} cores, load average at the start "
                 f"{data['machine']['load_average_start'][0]:.1f}")
    data["process_peak_rss_mb"] = Memory.process_peak()
    data["machine"]["load_average_end"] = list(os.getloadavg())
    try:
        for name, v in data["scenes"].items():
            if "f12" in v:
                data["charts"] += chart_f12(name, v["f12"], out)
            if "orbit" in v:
                data["charts"] += chart_orbit(name, v["orbit"], out)
        if "scaling" in data:
            data["charts"] += chart_scaling(data["scaling"], out)
        if data.get("stability", {}).get("cases"):
            data["charts"] += chart_stability(data["stability"], out)
        for name, v in data.get("viewport", {}).get("scenes", {}).items():
            data["charts"] += chart_viewport(name, v, out)
    except ImportError as e:
        data["charts_error"] = f"matplotlib is needed for the charts: {e}"
    data["charts"] = [os.path.relpath(p, out) for p in data["charts"]]
    data["summary_markdown"] = (summary_markdown(data) + faults_markdown(data) + stability_markdown(data)
                                + viewport_markdown(data))
    with open(os.path.join(out, "bench.json"), "w") as f:
        json.dump(data, f, indent=1, default=float)
        f.write("\n")
    with open(os.path.join(out, "summary.md"), "w") as f:
        f.write(data["summary_markdown"])


def run(args):
    """The whole bench as ``args`` say (see ``main``); writes its outputs and returns the data of bench.json."""
    mode, prof = _profile(args)
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    log = Log()
    tmp = tempfile.mkdtemp(prefix="ilv_bench_")
    bpy = bpy_module()
    t_start = time.perf_counter()
    data = {"schema": SCHEMA, "mode": mode, "settings": prof, "started": time.strftime("%Y-%m-%d %H:%M:%S"),
            "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
                        "bpy": bpy.app.version_string, "load_average_start": list(os.getloadavg())},
            "scenes": {}, "table1": [], "charts": []}
    try:
        oidn = data["oidn"] = check_oidn(tmp)
        log(f"OpenImageDenoise available: {oidn['available']}")
        for spec in prof["scenes"] if {"f12", "orbit", "table1"} & set(prof["parts"]) else ():
            name = scene_name(spec)  # the parts take the spec (a name or a file), the outputs its short name
            entry = data["scenes"].setdefault(name, {})
            if "f12" in prof["parts"]:
                entry["f12"] = bench_f12(spec, prof, log, tmp, oidn)
            if "orbit" in prof["parts"]:
                entry["orbit"] = bench_orbit(spec, prof, log, tmp, oidn)
            if "table1" in prof["parts"]:
                data["table1"].append(table1_row(name, entry["orbit"]))
            # what is measured so far, in case a long run is cut off (``partial`` says so)
            _write_outputs(data, prof, mode, out, t_start, partial=True)
        if "scaling" in prof["parts"]:
            data["scaling"] = bench_scaling(prof, log, tmp)
        if "faults" in prof["parts"]:
            data["faults"] = bench_faults(prof, log, tmp)
        if "stability" in prof["parts"]:
            data["stability"] = {"settings": prof["stability"], "cases": {}}
            bench_stability(prof, log, tmp, oidn, data["stability"]["cases"],
                            save=lambda: _write_outputs(data, prof, mode, out, t_start, partial=True))
        if "viewport" in prof["parts"]:
            data["viewport"] = {"settings": prof["viewport"], "scenes": {}}
            bench_viewport(prof, log, tmp, oidn, data["viewport"]["scenes"],
                           save=lambda: _write_outputs(data, prof, mode, out, t_start, partial=True))
            data["viewport"]["memory"] = viewport_memory(prof, log, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    _write_outputs(data, prof, mode, out, t_start, partial=False)
    log(f"wrote {os.path.join(out, 'bench.json')}, summary.md and {len(data['charts'])} charts")
    return data


def main(argv=None):
    """Command-line entry (``python -m benchmarks.bench``); also the ``--scaling-point`` child's."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.bench", description=sys.modules[__package__].__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", nargs="+", metavar="SCENE",
                   help=f"any of {', '.join(ALL_SCENES)}, a .blend or a builder .py (as `render` takes); default: "
                   "the paper's four (stability: the stress scenes); scaling and faults take the first")
    p.add_argument("--quick", action="store_true", help="small images, few points: a few minutes on 2 cores")
    p.add_argument("--tiny", action="store_true", help=argparse.SUPPRESS)  # the test suite's size
    p.add_argument("--out", default=os.path.join(ROOT, "out", "bench"), help="output folder (default out/bench)")
    p.add_argument("--parts", nargs="+", choices=PARTS,
                   help=f"only these parts (table1 needs orbit); default: {' '.join(DEFAULT_PARTS)}")
    p.add_argument("--f12-resolution", type=int, metavar="N", help="square size of the F12 part")
    p.add_argument("--orbit-resolution", type=int, metavar="N", help="square size of the orbit / Table 1 part")
    p.add_argument("--reference-samples", type=int, metavar="N",
                   help="samples of the F12 and the viewport part's Cycles references")
    p.add_argument("--still-reference-samples", type=int, metavar="N",
                   help="viewport part: samples of the stopped view's own reference (default: --reference-samples; "
                        "the time to relMSE 0.003 needs one whose own error is well below it)")
    p.add_argument("--budget-ms", type=float, nargs="+", metavar="MS", help="viewport part: the frame budgets")
    p.add_argument("--still-s", type=float, metavar="S", help="viewport part: seconds of the stopped view")
    p.add_argument("--reference-every", type=int, metavar="K",
                   help="viewport part: a reference (and the errors) at every K-th frame and the last (default 4)")
    p.add_argument("--viewport-resolution", type=int, nargs=2, metavar=("W", "H"),
                   help="viewport part: one resolution instead of the profile's")
    p.add_argument("--scaling-point", help=argparse.SUPPRESS)  # a child process: one scaling measurement
    p.add_argument("--fault-run", help=argparse.SUPPRESS)  # a child process: one long run of the faults part
    p.add_argument("--result", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.scaling_point or args.fault_run:
        result = (scaling_point(json.loads(args.scaling_point)) if args.scaling_point
                  else fault_run(json.loads(args.fault_run)))
        with open(args.result, "w") as f:
            json.dump(result, f, default=float)
        return 0
    data = run(args)
    print(data["summary_markdown"])
    return 0
