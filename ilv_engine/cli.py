"""The command line: ``python -m ilv_engine <command> ...``.

Commands
  render SCENE --method rt --out OUT.exr [--resolution W H] [--json STATS.json] [--denoise]
  cycles SCENE --samples N --out OUT.exr [--resolution W H] [--json STATS.json] [--denoise]
  compare IMAGE.exr REFERENCE.exr [--json OUT.json]
  orbit SCENE --method rt|rc|ilv --frames N --degrees D --out DIR [--json STATS.json]
        [--fraction F | --budget-ms T]
  accuracy SCENE [--resolution W H] [--reference-samples N] [render flags] [--json OUT.json]
      renders SCENE with the RT and compares it with a cached Cycles reference of the
      same .blend (relMSE with eps 0.01, HDR-FLIP, mean radiance ratio, times)

SCENE is a ``.blend`` file, a sample-scene builder ``.py`` or a sample-scene name
(``cornell_box_1``, ``cornell_box_2``, ``sphere_flake_1``, ``sphere_flake_3``).
A .blend renders with the ILV Preview settings saved in it (as ``blender -b SCENE.blend -E
ILV_PREVIEW`` does: samples, gathers, criteria, bounces, seed, method, viewport budget); flags
override them. Without saved settings the method is rt (render, accuracy) or ilv (orbit).
Images are linear OpenEXR; the render's passes are stored as layers. Default output paths
(``out/``, the Cycles references' ``.cache/``) are relative to the working directory.
The benchmarks are development scripts in the repository's ``benchmarks/`` (not in the extension).

Errors
  A user error (a flag out of range, a scene that cannot be opened, an output that cannot be
  written, a camera whose transform is not finite, images of different sizes) prints one line,
  ``python -m ilv_engine CMD: error: ...``, and exits with 2; the values and the outputs are
  checked before anything renders. Anything else is a bug: one line ``... internal error: ...``,
  exit code 1, and the traceback with ``--debug`` (or ILV_PREVIEW_DEBUG=1). Ctrl+C exits with 130.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import time
import traceback

import numpy as np

from .blender.scenes import SceneError, load_scene, scene_name, scene_path

# Blender's range of Output > Resolution X / Y (RenderSettings.resolution_x hard_min / hard_max): a value
# outside it is clamped by Blender without a word, so the command line refuses it instead.
RESOLUTION_RANGE = (4, 65536)
USER_ERROR = 2


class CLIError(Exception):
    """A user error: printed as one line and exit code 2 (see the module docstring)."""


def _number(kind, ok, rule):
    """An argparse ``type``: a finite ``kind`` (int or float) for which ``ok(value)`` holds."""
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if kind is int else 'a number'}") \
                from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text} is not a finite number")
        if not ok(value):
            raise argparse.ArgumentTypeError(f"{text} is out of range: must be {rule}")
        return value

    parse.__name__ = kind.__name__
    return parse


COUNT = _number(int, lambda v: v >= 1, ">= 1")
SEED = _number(int, lambda v: v >= 0, ">= 0")
PIXELS = _number(int, lambda v: RESOLUTION_RANGE[0] <= v <= RESOLUTION_RANGE[1],
                 "between {} and {} (Blender's resolution range)".format(*RESOLUTION_RANGE))
PHOTONS = _number(int, lambda v: 0 <= v <= 1 << 24, "between 0 and 16777216")
FINITE = _number(float, lambda v: True, "finite")
POSITIVE = _number(float, lambda v: v > 0, "> 0")
FRACTION = _number(float, lambda v: 0 < v <= 1, "in (0, 1]")


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        """One line (argparse prints the whole usage first), exit code 2."""
        self.exit(USER_ERROR, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _import_bpy():
    import bpy  # noqa: PLC0415

    return bpy


@contextlib.contextmanager
def scene_settings_registered():
    """``Scene.ilv_preview`` and the render engine registered while a command runs, so that a .blend's
    saved ILV Preview settings are read (Blender exposes a .blend's add-on settings only where their
    properties are registered) and its render engine is known. Nothing is done where they already
    are (the add-on registered in this process); what this registered is unregistered after."""
    bpy = _import_bpy()
    if hasattr(bpy.types.Scene, "ilv_preview"):
        yield
        return
    from .blender import engine, properties  # noqa: PLC0415

    properties.register()
    engine.register()
    try:
        yield
    finally:
        engine.unregister()
        properties.unregister()


def saved_settings(scene):
    """The scene's ILV Preview properties if the scene holds them (saved in its .blend, or set by a
    builder), else None. Ask before anything reads ``scene.ilv_preview``: reading creates them."""
    if not hasattr(type(scene), "ilv_preview"):
        return None
    getter = getattr(scene, "bl_system_properties_get", None)  # Blender 5.0 keeps them apart from custom ones
    stored = getter() if getter is not None else scene
    return scene.ilv_preview if stored is not None and "ilv_preview" in stored.keys() else None


def settings_for(scene, args):
    """RenderSettings from the scene's ILV Preview properties (if present) and command-line overrides."""
    from .settings import RenderSettings  # noqa: PLC0415

    st = RenderSettings()
    props = getattr(scene, "ilv_preview", None)
    if props is not None:
        from .blender.properties import settings_from_properties  # noqa: PLC0415

        st = settings_from_properties(props, scene.render)
    changes = {}
    for flag, names in (("samples", ["pixel_samples"]), ("gather", ["gather_m", "gather_n"]),
                        ("light_samples", ["light_samples"]), ("caustic_photons", ["caustic_photons"]),
                        ("seed", ["seed"]), ("threads", ["threads"])):
        value = getattr(args, flag, None)
        if value is not None:
            changes.update(zip(names, value if len(names) == 2 else [value]))
    return st.with_(**changes)


def ilv_settings_for(scene, args):
    """ILV cache settings from the scene's properties (if present) and command-line overrides."""
    from .ilv import ILVSettings  # noqa: PLC0415

    props = getattr(scene, "ilv_preview", None)
    if props is not None:
        from .blender.properties import ilv_settings_from_properties  # noqa: PLC0415

        ilv = ilv_settings_from_properties(props)
    else:
        ilv = ILVSettings()
    if getattr(args, "record_gather", None) is not None:
        ilv.gather_m, ilv.gather_n = args.record_gather
    for name in ("leak_guard", "neighbour_clamping", "clamp_extrapolation"):  # the stability mitigations
        if getattr(args, name, None) is not None:
            setattr(ilv, name, bool(getattr(args, name)))
    return ilv


def method_for(scene, args, default, viewport=False):
    """``--method``, else the method saved in the scene (the viewport's Ray Tracing is rc), else ``default``."""
    props = saved_settings(scene)
    if args.method is None:
        if props is None:
            args.method = default
        else:
            from .blender.properties import method_of  # noqa: PLC0415

            args.method = method_of(props, viewport)
    if props is not None:
        args.diagnostics = getattr(args, "diagnostics", False) or bool(props.diagnostics)
    return props


def check_output(path, flag, folder=False):
    """Refuse now, before anything renders, an output ``path`` that cannot be written (``folder``: a
    folder of frames); makes its parent folders as writing it would."""
    if not path:
        return
    full = os.path.abspath(path)
    if os.path.exists(full) and os.path.isdir(full) != folder:
        raise CLIError(f"{flag} {path}: is a {'file, not a folder' if folder else 'folder, not a file'}")
    parent = full if folder else os.path.dirname(full)
    existing = parent
    while not os.path.exists(existing):
        existing = os.path.dirname(existing)
    if not os.path.isdir(existing):
        raise CLIError(f"{flag} {path}: {existing} is a file, not a folder")
    try:
        os.makedirs(parent, exist_ok=True)
    except OSError as exc:
        raise CLIError(f"{flag} {path}: cannot make its folder: {exc.strerror or exc}") from None
    target = full if os.path.exists(full) else parent
    if not os.access(target, os.W_OK):
        raise CLIError(f"{flag} {path}: {target} is not writable")


def export_model(bpy):
    """The scene model of the open scene, its messages printed; a user error if it cannot be viewed."""
    from .blender.export import export_scene  # noqa: PLC0415
    from .camera import view_problem  # noqa: PLC0415

    model = export_scene(bpy.context.evaluated_depsgraph_get())
    for m in model.messages:
        print("ILV Preview:", m, file=sys.stderr)
    if model.camera is None:
        raise CLIError("the scene has no camera")
    problem = view_problem(model.camera, "camera")  # NaN, a zero scale, a singular projection
    if problem:
        raise CLIError(problem)
    return model


def check_arguments(args):
    """What can be checked before ``bpy`` is imported and anything renders: the scene spec names a
    file or a sample scene, and the outputs (``--out``, ``--json``) can be written."""
    if getattr(args, "scene", None):
        scene_path(args.scene)
    out = args.out if args.command != "accuracy" else args.out or os.path.join("out", "accuracy.exr")
    check_output(out, "--out", folder=args.command == "orbit")
    check_output(args.json, "--json")


def cmd_render(args):
    _emit(run_render(args), args.json)


def run_render(args):
    """Render ``args.scene`` to ``args.out``; returns the stats."""
    from .imageio import write_exr  # noqa: PLC0415
    from .integrator import PASSES, RenderContext  # noqa: PLC0415
    from .methods import render  # noqa: PLC0415

    bpy = _import_bpy()
    t_start = time.perf_counter()
    scene = load_scene(args.scene, args.resolution)
    method_for(scene, args, "rt")
    if args.out is None:  # accuracy's default
        args.out = os.path.join("out", f"{scene_name(args.scene)}_{args.method}_{args.resolution[0]}x"
                                       f"{args.resolution[1]}.exr")
    st = settings_for(scene, args)
    if getattr(args, "denoise", None) is not None:  # render --denoise / --no-denoise (else the scene's)
        st = st.with_(denoise=args.denoise)
    t_export = time.perf_counter()
    model = export_model(bpy)
    t_export = time.perf_counter() - t_export
    t_build = time.perf_counter()
    ctx = RenderContext.build(model)
    t_build = time.perf_counter() - t_build
    result, _ = render(ctx, model.camera, st, args.method, ilv_settings=ilv_settings_for(scene, args),
                       diagnostics=args.diagnostics)
    for m in ctx.render_messages():
        print("ILV Preview:", m, file=sys.stderr)
    combined, denoise_layers, problem = result.combined, {}, None
    if st.denoise:  # F12's layers: Combined denoised, "Noisy Image", "Denoising Albedo" / "Normal"
        from .denoise import denoise_render  # noqa: PLC0415

        combined, denoise_layers, problem = denoise_render(ctx, model.camera, st, combined)
        if problem:
            print(f"ILV Preview: {problem}", file=sys.stderr)
    layers = {"": combined}
    layers.update({PASSES[c]: img for c, img in result.passes.items()})
    layers.update({name: img[..., None] for name, img in result.diagnostics.items()})
    layers.update(denoise_layers)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    write_exr(args.out, layers)
    stats = {"method": args.method, "scene": args.scene, "width": model.camera.width, "height": model.camera.height,
             "seconds": time.perf_counter() - t_start, "render_seconds": result.stats["seconds"],
             "export_seconds": t_export, "build_seconds": t_build, "rays": result.stats["rays"],
             "triangles": model.triangle_count, "settings": st.as_dict(),
             "mean_radiance": float(combined.mean()),
             "denoised": bool(st.denoise and denoise_layers and problem is None)}
    stats.update({key: result.stats[key] for key in ILV_STAT_KEYS if key in result.stats})
    return stats


def cmd_cycles(args):
    from .blender.reference import render_cycles  # noqa: PLC0415

    scene = load_scene(args.scene, args.resolution)
    stats = render_cycles(scene, args.out, samples=args.samples, denoise=args.denoise, seed=args.seed or 0)
    stats["scene"] = args.scene
    _emit(stats, args.json)


ILV_STAT_KEYS = ("records_created", "records_reused", "records", "mean_weight", "bytes_per_record", "gather_rays",
                 "caustic_photons", "caustic_photons_shot", "caustic_passes", "caustic_radius", "caustic_seconds",
                 "caustic_bytes")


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


def read_image(path):
    """The RGB of an OpenEXR image; a user error if it is missing or unreadable."""
    from .imageio import read_rgb  # noqa: PLC0415

    if not os.path.isfile(path):
        raise CLIError(f"{path}: no such file" if not os.path.exists(path) else f"{path}: is not a file")
    try:
        return read_rgb(path)
    except Exception as exc:  # a truncated or foreign file fails anywhere in the decoder
        raise CLIError(f"{path}: cannot read it as an OpenEXR image ({type(exc).__name__}: {exc})") from exc


def cmd_compare(args):
    img, ref = read_image(args.image), read_image(args.reference)
    if img.shape != ref.shape:
        raise CLIError(f"the images differ in size: {args.image} is {img.shape[1]} x {img.shape[0]}, "
                       f"{args.reference} is {ref.shape[1]} x {ref.shape[0]}")
    _emit(errors(img, ref), args.json)


def cmd_accuracy(args):
    from .blender.reference import cached_reference  # noqa: PLC0415

    res = tuple(args.resolution or (512, 512))
    args.resolution = res  # the render must match the reference's size
    ref, ref_stats = cached_reference(args.scene, res, args.reference_samples, load_scene)
    stats = run_render(args)
    report = {"scene": args.scene, "method": args.method, "width": res[0], "height": res[1],
              "seconds": stats["seconds"], "render_seconds": stats["render_seconds"], "rays": stats["rays"],
              "settings": stats["settings"],
              "reference": {"renderer": "cycles", "samples": args.reference_samples,
                            "seconds": ref_stats.get("seconds")}, "image": args.out}
    report.update(errors(read_image(args.out), ref))
    report.update({key: stats[key] for key in ILV_STAT_KEYS if key in stats})
    _emit(report, args.json)


def cmd_orbit(args):
    """Frames of an orbit through the viewport session (the same code the viewport uses)."""
    from .imageio import write_exr  # noqa: PLC0415
    from .camera import orbit_cameras  # noqa: PLC0415
    from .session import ViewportSession  # noqa: PLC0415

    bpy = _import_bpy()
    scene = load_scene(args.scene, args.resolution)
    props = method_for(scene, args, "ilv", viewport=True)
    if props is not None and args.fraction is None and args.budget_ms is None:  # the saved viewport budget
        from .blender.properties import typed  # noqa: PLC0415

        if props.viewport_budget == "TIME":
            args.budget_ms = typed(props.viewport_budget_ms)
        else:
            args.fraction = typed(props.viewport_fraction)
    st = settings_for(scene, args)
    model = export_model(bpy)
    session = ViewportSession(model, st, args.method, ilv_settings_for(scene, args),
                              fraction=args.fraction if args.fraction is not None else 0.08,
                              budget_ms=args.budget_ms, seed=args.seed or 0)
    os.makedirs(args.out, exist_ok=True)
    frames = []
    t0 = time.perf_counter()
    try:
        for k, cam in enumerate(orbit_cameras(model.camera, model, args.frames, args.degrees)):
            res = session.step(cam)
            write_exr(os.path.join(args.out, f"frame_{k:04d}.exr"), res.image)
            frames.append(res.stats)
            print(f"frame {k}: {res.stats['ms']:.0f} ms, {res.stats['pixels']} pixels", file=sys.stderr)
    finally:
        session.close()
    ms = [f["ms"] for f in frames]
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


def build_parser():
    p = _Parser(prog="python -m ilv_engine", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--debug", action="store_true", help="print the traceback of an error (or ILV_PREVIEW_DEBUG=1)")
    sub = p.add_subparsers(dest="command", required=True)

    def scene_flags(sp, out_help=None, out_required=True):
        sp.add_argument("scene")
        sp.add_argument("--out", required=out_required, help=out_help)
        sp.add_argument("--resolution", type=PIXELS, nargs=2, metavar=("W", "H"))
        sp.add_argument("--json")
        sp.add_argument("--seed", type=SEED)

    def sampling_flags(sp, samples_help="pixel samples"):
        sp.add_argument("--record-gather", type=COUNT, nargs=2, metavar=("M", "N"),
                        help="hemisphere cells of an ILV record's gather")
        sp.add_argument("--samples", type=COUNT, help=samples_help)
        sp.add_argument("--gather", type=COUNT, nargs=2, metavar=("M", "N"), help="hemisphere cells (eq. 5)")
        sp.add_argument("--light-samples", type=COUNT)
        sp.add_argument("--caustic-photons", type=PHOTONS,
                        help="photons shot at the mirrors and glass per pass for the caustics "
                             "(0: the gathers find them)")
        sp.add_argument("--threads", type=COUNT)
        for flag, what in (("leak-guard", "an occlusion ray between each point and its records (default on)"),
                           ("neighbour-clamping", "record radii within a neighbour's plus their distance"),
                           ("clamp-extrapolation", "gradient-extrapolated irradiance within its records' range")):
            sp.add_argument(f"--{flag}", action=argparse.BooleanOptionalAction, default=None,
                            help=f"ilv: {what} (default: the scene's saved setting)")

    def render_flags(sp):
        sp.add_argument("--method", choices=["rt", "ilv"], help="default: the scene's saved method, else rt")
        sampling_flags(sp)
        sp.add_argument("--diagnostics", action="store_true",
                        help="ilv: add the layers 'ILV Weight' (W, section 4.4) and 'ILV Records' (record positions)")

    r = sub.add_parser("render", help="render a scene with ILV Preview")
    scene_flags(r)
    render_flags(r)
    r.add_argument("--denoise", action=argparse.BooleanOptionalAction, default=None,
                   help="denoise with Blender's OpenImageDenoise (layers 'Noisy Image', 'Denoising Albedo', "
                        "'Denoising Normal' added; default: the scene's Denoise setting)")
    r.set_defaults(func=cmd_render)

    o = sub.add_parser("orbit", help="frames of a camera orbit through the viewport session")
    scene_flags(o, out_help="folder for frame_0000.exr ...")
    o.add_argument("--method", choices=["rt", "rc", "ilv"], help="default: the scene's saved method, else ilv")
    o.add_argument("--frames", type=COUNT, default=40)
    o.add_argument("--degrees", type=FINITE, default=20.0)
    sampling_flags(o, samples_help="pixel samples of the rt method")
    budget = o.add_mutually_exclusive_group()
    budget.add_argument("--fraction", type=FRACTION, help="share of pixels recomputed per frame (default 0.08)")
    budget.add_argument("--budget-ms", type=POSITIVE, help="frame-time target in milliseconds")
    o.set_defaults(func=cmd_orbit)

    a = sub.add_parser("accuracy", help="render with ILV Preview and compare with a cached Cycles reference")
    scene_flags(a, out_required=False)
    a.add_argument("--reference-samples", type=COUNT, default=2048)
    render_flags(a)
    a.set_defaults(func=cmd_accuracy)

    c = sub.add_parser("cycles", help="render a scene with Cycles (the reference)")
    scene_flags(c)
    c.add_argument("--samples", type=COUNT, default=1024)
    c.add_argument("--denoise", action="store_true")
    c.set_defaults(func=cmd_cycles)

    m = sub.add_parser("compare", help="relMSE (eps 0.01), HDR-FLIP and mean of IMAGE against REFERENCE")
    m.add_argument("image")
    m.add_argument("reference")
    m.add_argument("--json")
    m.set_defaults(func=cmd_compare, out=None, opens_scene=False)
    return p


def main(argv=None):
    """Run one command; errors end in ``SystemExit`` after one line on stderr (see the module docstring)."""
    p = build_parser()
    args = p.parse_args(argv)
    prog = f"{p.prog} {args.command}"
    debug = args.debug or os.environ.get("ILV_PREVIEW_DEBUG", "") not in ("", "0")
    try:
        check_arguments(args)
        with scene_settings_registered() if getattr(args, "opens_scene", True) else contextlib.nullcontext():
            args.func(args)
    except (CLIError, SceneError, OSError) as exc:
        if debug:
            traceback.print_exc()
        print(f"{prog}: error: {exc}", file=sys.stderr)
        raise SystemExit(USER_ERROR) from None
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        raise SystemExit(130) from None
    except Exception as exc:
        if debug:
            traceback.print_exc()
        print(f"{prog}: internal error: {type(exc).__name__}: {exc}"
              + ("" if debug else " (run with --debug or ILV_PREVIEW_DEBUG=1 for the traceback)"), file=sys.stderr)
        raise SystemExit(1) from None
    return 0
