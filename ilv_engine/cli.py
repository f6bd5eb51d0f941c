"""The command line: ``python -m ilv_engine <command> ...``.

Commands
  render SCENE --method rt --out OUT.exr [--resolution W H] [--json STATS.json]
  cycles SCENE --samples N --out OUT.exr [--resolution W H] [--json STATS.json] [--denoise]
  compare IMAGE.exr REFERENCE.exr [--json OUT.json]
  orbit SCENE --method rt|rc|ilv --frames N --degrees D --out DIR [--json STATS.json]
        [--fraction F | --budget-ms T]
  accuracy SCENE [--resolution W H] [--reference-samples N] [render flags] [--json OUT.json]
      renders SCENE with the RT and compares it with a cached Cycles reference of the
      same .blend (relMSE with eps 0.01, HDR-FLIP, mean radiance ratio, times)

SCENE is a ``.blend`` file, a sample-scene builder ``.py`` or a sample-scene name
(``cornell_box_1``, ``cornell_box_2``, ``sphere_flake_1``, ``sphere_flake_3``).
Images are linear OpenEXR; the render's passes are stored as layers. Default output paths
(``out/``, the Cycles references' ``.cache/``) are relative to the working directory.
The benchmarks are development scripts in the repository's ``benchmarks/`` (not in the extension).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from .blender.scenes import load_scene, scene_name


def _import_bpy():
    import bpy  # noqa: PLC0415

    return bpy


def settings_for(scene, args):
    """RenderSettings from the scene's ILV Preview properties (if present) and command-line overrides."""
    from .settings import RenderSettings  # noqa: PLC0415

    st = RenderSettings()
    props = getattr(scene, "ilv_preview", None)
    if props is not None:
        from .blender.properties import settings_from_properties  # noqa: PLC0415

        st = settings_from_properties(props)
    changes = {}
    if getattr(args, "samples", None):
        changes["pixel_samples"] = args.samples
    if getattr(args, "gather", None):
        changes["gather_m"], changes["gather_n"] = args.gather
    if getattr(args, "light_samples", None):
        changes["light_samples"] = args.light_samples
    if getattr(args, "seed", None) is not None:
        changes["seed"] = args.seed
    if getattr(args, "threads", None):
        changes["threads"] = args.threads
    return st.with_(**changes)


def cmd_render(args):
    _emit(run_render(args), args.json)


def run_render(args):
    """Render ``args.scene`` to ``args.out``; returns the stats."""
    from .blender.export import export_scene  # noqa: PLC0415
    from .imageio import write_exr  # noqa: PLC0415
    from .integrator import PASSES, RenderContext  # noqa: PLC0415
    from .methods import render  # noqa: PLC0415

    bpy = _import_bpy()
    t_start = time.perf_counter()
    scene = load_scene(args.scene, args.resolution)
    st = settings_for(scene, args)
    t_export = time.perf_counter()
    model = export_scene(bpy.context.evaluated_depsgraph_get())
    t_export = time.perf_counter() - t_export
    for m in model.messages:
        print("ILV Preview:", m, file=sys.stderr)
    if model.camera is None:
        raise SystemExit("the scene has no camera")
    t_build = time.perf_counter()
    ctx = RenderContext.build(model)
    t_build = time.perf_counter() - t_build
    result, _ = render(ctx, model.camera, st, args.method, ilv_settings=ilv_settings_for(scene, args),
                       diagnostics=getattr(args, "diagnostics", False))
    for m in ctx.shading.messages if ctx.shading is not None else ():
        print("ILV Preview:", m, file=sys.stderr)
    layers = {"": result.combined}
    layers.update({PASSES[c]: img for c, img in result.passes.items()})
    layers.update({name: img[..., None] for name, img in result.diagnostics.items()})
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    write_exr(args.out, layers)
    stats = {"method": args.method, "scene": args.scene, "width": model.camera.width, "height": model.camera.height,
             "seconds": time.perf_counter() - t_start, "render_seconds": result.stats["seconds"],
             "export_seconds": t_export, "build_seconds": t_build, "rays": result.stats["rays"],
             "triangles": model.triangle_count, "settings": st.as_dict(),
             "mean_radiance": float(result.combined.mean())}
    stats.update({key: result.stats[key] for key in ILV_STAT_KEYS if key in result.stats})
    return stats


def ilv_settings_for(scene, args):
    """ILV cache settings from the scene's properties (if present) and command-line overrides."""
    from .ilv import ILVSettings  # noqa: PLC0415

    props = getattr(scene, "ilv_preview", None)
    if props is not None:
        from .blender.properties import ilv_settings_from_properties  # noqa: PLC0415

        ilv = ilv_settings_from_properties(props)
    else:
        ilv = ILVSettings()
    if getattr(args, "record_gather", None):
        ilv.gather_m, ilv.gather_n = args.record_gather
    return ilv


def cmd_cycles(args):
    from .blender.reference import render_cycles  # noqa: PLC0415

    scene = load_scene(args.scene, args.resolution)
    stats = render_cycles(scene, args.out, samples=args.samples, denoise=args.denoise, seed=args.seed or 0)
    stats["scene"] = args.scene
    _emit(stats, args.json)


ILV_STAT_KEYS = ("records_created", "records_reused", "records", "mean_weight", "bytes_per_record", "gather_rays")


def errors(img, ref):
    """relMSE (eps 0.01), HDR-FLIP (when flip-evaluator is installed) and means of an image against a reference."""
    from .metrics import RELMSE_EPS, hdr_flip, mean_radiance, relmse  # noqa: PLC0415

    out = {"relmse": relmse(img, ref), "relmse_eps": RELMSE_EPS, "mean": mean_radiance(img),
           "reference_mean": mean_radiance(ref)}
    out["mean_ratio"] = out["mean"] / max(out["reference_mean"], 1e-12)
    try:
        out["flip"] = hdr_flip(img, ref)
    except ImportError:
        pass
    return out


def cmd_compare(args):
    from .imageio import read_rgb  # noqa: PLC0415

    _emit(errors(read_rgb(args.image), read_rgb(args.reference)), args.json)


def cmd_accuracy(args):
    from .imageio import read_rgb  # noqa: PLC0415
    from .blender.reference import cached_reference  # noqa: PLC0415

    res = tuple(args.resolution or (512, 512))
    ref, ref_stats = cached_reference(args.scene, res, args.reference_samples, load_scene)
    out = args.out or os.path.join("out", f"{scene_name(args.scene)}_{args.method}_{res[0]}x{res[1]}.exr")
    args.out = out
    stats = run_render(args)
    report = {"scene": args.scene, "method": args.method, "width": res[0], "height": res[1],
              "seconds": stats["seconds"], "render_seconds": stats["render_seconds"], "rays": stats["rays"],
              "settings": stats["settings"],
              "reference": {"renderer": "cycles", "samples": args.reference_samples,
                            "seconds": ref_stats.get("seconds")}, "image": out}
    report.update(errors(read_rgb(out), ref))
    report.update({key: stats[key] for key in ILV_STAT_KEYS if key in stats})
    _emit(report, args.json)


def cmd_orbit(args):
    """Frames of an orbit through the viewport session (the same code the viewport uses)."""
    from .blender.export import export_scene  # noqa: PLC0415
    from .imageio import write_exr  # noqa: PLC0415
    from .camera import orbit_cameras  # noqa: PLC0415
    from .session import ViewportSession  # noqa: PLC0415

    bpy = _import_bpy()
    scene = load_scene(args.scene, args.resolution)
    st = settings_for(scene, args)
    model = export_scene(bpy.context.evaluated_depsgraph_get())
    for m in model.messages:
        print("ILV Preview:", m, file=sys.stderr)
    if model.camera is None:
        raise SystemExit("the scene has no camera")
    session = ViewportSession(model, st, args.method, ilv_settings_for(scene, args),
                              fraction=args.fraction if args.fraction is not None else 0.08,
                              budget_ms=args.budget_ms, seed=args.seed or 0)
    os.makedirs(args.out, exist_ok=True)
    frames = []
    t0 = time.perf_counter()
    for k, cam in enumerate(orbit_cameras(model.camera, model, args.frames, args.degrees)):
        res = session.step(cam)
        write_exr(os.path.join(args.out, f"frame_{k:04d}.exr"), res.image)
        frames.append(res.stats)
        print(f"frame {k}: {res.stats['ms']:.0f} ms, {res.stats['pixels']} pixels", file=sys.stderr)
    ms = [f["ms"] for f in frames]
    session.close()
    _emit({"method": args.method, "scene": args.scene, "width": model.camera.width, "height": model.camera.height,
           "degrees": args.degrees, "fraction": args.fraction, "budget_ms": args.budget_ms,
           "seconds": time.perf_counter() - t0, "median_ms_after_first": float(np.median(ms[1:])) if len(ms) > 1
           else None, "first_ms": ms[0], "frames": frames}, args.json)


def _emit(stats, path):
    text = json.dumps(stats, indent=2)
    print(text)
    if path:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        with open(path, "w") as f:
            f.write(text + "\n")


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m ilv_engine", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp):
        sp.add_argument("scene")
        sp.add_argument("--out", required=True)
        sp.add_argument("--resolution", type=int, nargs=2, metavar=("W", "H"))
        sp.add_argument("--json")
        sp.add_argument("--seed", type=int)

    def render_flags(sp):
        sp.add_argument("--method", choices=["rt", "ilv"], default="rt")
        sp.add_argument("--record-gather", type=int, nargs=2, metavar=("M", "N"),
                        help="hemisphere cells of an ILV record's gather")
        sp.add_argument("--samples", type=int, help="pixel samples")
        sp.add_argument("--gather", type=int, nargs=2, metavar=("M", "N"), help="hemisphere cells (eq. 5)")
        sp.add_argument("--light-samples", type=int)
        sp.add_argument("--threads", type=int)
        sp.add_argument("--diagnostics", action="store_true",
                        help="ilv: add the layers 'ILV Weight' (W, section 4.4) and 'ILV Records' (record positions)")

    r = sub.add_parser("render", help="render a scene with ILV Preview")
    common(r)
    render_flags(r)
    r.set_defaults(func=cmd_render)

    o = sub.add_parser("orbit", help="frames of a camera orbit through the viewport session")
    o.add_argument("scene")
    o.add_argument("--out", required=True, help="folder for frame_0000.exr ...")
    o.add_argument("--resolution", type=int, nargs=2, metavar=("W", "H"))
    o.add_argument("--json")
    o.add_argument("--seed", type=int)
    o.add_argument("--method", choices=["rt", "rc", "ilv"], default="ilv")
    o.add_argument("--frames", type=int, default=40)
    o.add_argument("--degrees", type=float, default=20.0)
    o.add_argument("--record-gather", type=int, nargs=2, metavar=("M", "N"))
    o.add_argument("--samples", type=int, help="pixel samples of the rt method")
    o.add_argument("--gather", type=int, nargs=2, metavar=("M", "N"))
    o.add_argument("--light-samples", type=int)
    o.add_argument("--threads", type=int)
    budget = o.add_mutually_exclusive_group()
    budget.add_argument("--fraction", type=float, help="share of pixels recomputed per frame (default 0.08)")
    budget.add_argument("--budget-ms", type=float, help="frame-time target in milliseconds")
    o.set_defaults(func=cmd_orbit)

    a = sub.add_parser("accuracy", help="render with ILV Preview and compare with a cached Cycles reference")
    a.add_argument("scene")
    a.add_argument("--out")
    a.add_argument("--resolution", type=int, nargs=2, metavar=("W", "H"))
    a.add_argument("--json")
    a.add_argument("--seed", type=int)
    a.add_argument("--reference-samples", type=int, default=2048)
    render_flags(a)
    a.set_defaults(func=cmd_accuracy)

    c = sub.add_parser("cycles", help="render a scene with Cycles (the reference)")
    common(c)
    c.add_argument("--samples", type=int, default=1024)
    c.add_argument("--denoise", action="store_true")
    c.set_defaults(func=cmd_cycles)

    m = sub.add_parser("compare", help="relMSE (eps 0.01), HDR-FLIP and mean of IMAGE against REFERENCE")
    m.add_argument("image")
    m.add_argument("reference")
    m.add_argument("--json")
    m.set_defaults(func=cmd_compare)

    args = p.parse_args(argv)
    args.func(args)
    return 0
