"""The faults part: the long runs of issue 19's fault cases, each in a fresh child process
(``--fault-run``), so that its peak resident memory is its own.

* ``big_f12``: F12 (Blender's ``render.render`` operator, the add-on's engine registered) of a
  sphereflake of about 5M triangles with the scene's own ILV Preview settings, after a first F12 of
  one sphere (which loads the kernels): the time of the scene's build and of the F12 (export, ray
  tracer, render, the image written), the peak RSS of each, the RSS the process keeps after the F12 (the
  last-F12 cache included) and after a file load (which frees that cache), the image's finite share.
* ``random_views``: ``count`` random viewport views (:func:`random_views`) one after the other
  through one ``ViewportSession`` made as the viewport makes it (progressive first pictures), per
  method: frame times, the frames that were not finite, the exceptions, peak RSS and the RSS
  growth of the second half of the run (a leak shows there).
* ``resize_storm``: a still camera and a viewport resized ``count`` times (:func:`resize_sizes`:
  1 x 1, 3 x 1000, 1000 x 3, random sizes, a 3840 x 2160 one every ``uhd_every`` frames), the
  storm run ``passes`` times: the same figures, the growth measured between the passes.

:func:`random_views` and :func:`resize_sizes` are also the fault suite's (``tests/faults/
test_known_cases.py``), at a few hundred small views.
"""
from __future__ import annotations

import os
import tempfile
import time
import traceback

import numpy as np

from ilv_engine.scene import Camera

from .common import ROOT, Memory, median

UHD = (3840, 2160)
EXTREME_SIZES = [(1, 1), (3, 1000), (1000, 3)]


def random_views(bounds, count, seed=0, max_size=64, min_size=1):
    """``count`` random :class:`Camera` views of a scene whose geometry spans ``bounds`` (lo, hi).

    Eyes anywhere in the box grown by half its size on each side (inside the scene, outside it,
    in its walls), looking at a random point of the box (at least 1 % of its diagonal away), a
    random roll; a fifth orthographic (scale 0.05-3 diagonals), the rest perspective (5-170
    degrees); near clip 1e-4-1 diagonals, far 10-1e5 times near; sizes ``min_size``-``max_size``
    each way."""
    rng = np.random.default_rng([seed, 19])
    if bounds is None:
        lo, hi = -np.ones(3), np.ones(3)
    else:
        lo, hi = (np.asarray(b, np.float64) for b in bounds)
    size = np.maximum(hi - lo, 1e-3)
    diagonal = float(np.linalg.norm(size))
    out = []
    while len(out) < count:
        eye = lo + size * rng.uniform(-0.5, 1.5, 3)
        target = lo + size * rng.uniform(0.0, 1.0, 3)
        up = rng.normal(size=3)
        forward = target - eye
        if np.linalg.norm(forward) < 0.01 * diagonal or np.linalg.norm(np.cross(forward, up)) < 1e-3 * np.linalg.norm(
                forward) * np.linalg.norm(up):
            continue  # not a view: eye on the target, or the up vector along the view
        width, height = (int(v) for v in rng.integers(min_size, max_size + 1, 2))
        near = diagonal * 10 ** rng.uniform(-4, 0)
        far = near * 10 ** rng.uniform(1, 5)
        ortho = rng.random() < 0.2
        out.append(Camera.look_at(eye, target, up, fov_deg=float(rng.uniform(5, 170)), width=width, height=height,
                                  near=near, far=far, ortho_scale=diagonal * rng.uniform(0.05, 3) if ortho else None))
    return out


def resize_sizes(count, seed=0, max_size=1920, uhd_every=0):
    """``count`` viewport sizes (width, height): the extremes (1 x 1, 3 x 1000, 1000 x 3) first, then
    random ones from 1 to ``max_size`` each way (a quarter of them thin: 1-8 px one way), a
    3840 x 2160 one every ``uhd_every`` sizes (0: none)."""
    rng = np.random.default_rng([seed, 23])
    out = list(EXTREME_SIZES[:count])
    while len(out) < count:
        if uhd_every and len(out) % uhd_every == uhd_every - 1:
            out.append(UHD)
            continue
        w, h = (int(v) for v in rng.integers(1, max_size + 1, 2))
        if rng.random() < 0.25:
            w, h = (w, int(rng.integers(1, 9))) if rng.random() < 0.5 else (int(rng.integers(1, 9)), h)
        out.append((w, h))
    return out


# --------------------------------------------------------------------------- the child's measurements

def _frames(session, cameras, mem, half=None):
    """Step ``session`` through ``cameras``: frame times, non-finite frames, exceptions, RSS figures."""
    ms, nonfinite, errors = [], 0, []
    rss_half = None
    t_start = time.perf_counter()
    for k, cam in enumerate(cameras):
        if k == half:
            rss_half = mem.rss()
        t0 = time.perf_counter()
        try:
            image = session.step(cam).image
        except Exception as exc:  # noqa: BLE001  (counted and reported: finding one is the point of the run)
            errors.append({"frame": k, "error": f"{type(exc).__name__}: {exc}",
                           "trace": traceback.format_exc(limit=4)})
            continue
        ms.append(1000.0 * (time.perf_counter() - t0))
        if image.shape != (cam.height, cam.width, 3) or not np.isfinite(image).all():
            nonfinite += 1
    rss_end = mem.rss()
    return {"frames": len(cameras), "seconds": time.perf_counter() - t_start, "ms_median": median(ms),
            "ms_p95": float(np.percentile(ms, 95)) if ms else None, "ms_max": max(ms, default=None),
            "nonfinite_frames": nonfinite, "exceptions": len(errors), "first_errors": errors[:3],
            "rss_half_mb": rss_half, "rss_end_mb": rss_end,
            "growth_second_half_mb": None if rss_half is None else rss_end - rss_half}


def _viewport_model(scene_name):
    """The sample scene as the viewport exports it (no camera: the views bring their own)."""
    import bpy  # noqa: PLC0415

    from ilv_engine.blender.export import export_scene  # noqa: PLC0415
    from ilv_engine.blender.scenes import load_scene  # noqa: PLC0415

    load_scene(scene_name, (32, 32))
    return export_scene(bpy.context.evaluated_depsgraph_get(), camera=False)


def _viewport_session(model, spec):
    from ilv_engine.blender.viewport import VIEWPORT_RECORDS_PER_FRAME  # noqa: PLC0415
    from ilv_engine.ilv import ILVSettings  # noqa: PLC0415
    from ilv_engine.session import ViewportSession  # noqa: PLC0415
    from ilv_engine.settings import RenderSettings  # noqa: PLC0415

    return ViewportSession(model, RenderSettings(**spec.get("rt_settings", {})), spec["method"],
                           ILVSettings(**spec.get("ilv_settings", {})), fraction=spec["fraction"], seed=0,
                           progressive=True, records_per_frame=VIEWPORT_RECORDS_PER_FRAME)


def _random_views_run(spec, mem):
    model = _viewport_model(spec["scene"])
    cams = random_views(model.bounds(), spec["count"], seed=spec.get("seed", 0), max_size=spec["max_size"])
    session = _viewport_session(model, spec)
    before = mem.start()
    row = _frames(session, cams, mem, half=len(cams) // 2)
    session.close()
    row.update(method=spec["method"], triangles=model.triangle_count, rss_before_mb=before, peak_rss_mb=mem.peak(),
               pixels=int(sum(c.width * c.height for c in cams)))
    return row


def _resize_storm_run(spec, mem):
    model = _viewport_model(spec["scene"])
    lo, hi = (np.asarray(b, np.float64) for b in model.bounds())
    centre, size = (lo + hi) / 2, hi - lo
    eye = centre - np.array([0.0, 1.4 * float(np.linalg.norm(size)), 0.0])
    sizes = resize_sizes(spec["count"], seed=spec.get("seed", 0), max_size=spec["max_size"],
                         uhd_every=spec.get("uhd_every", 0))
    cams = [Camera.look_at(eye, centre, fov_deg=40, width=w, height=h) for w, h in sizes] * spec.get("passes", 2)
    session = _viewport_session(model, spec)
    before = mem.start()
    row = _frames(session, cams, mem, half=len(sizes) if spec.get("passes", 2) > 1 else None)
    session.close()
    row.update(method=spec["method"], sizes=len(sizes), passes=spec.get("passes", 2),
               uhd_frames=sum(s == UHD for s in sizes) * spec.get("passes", 2),
               largest=list(max(sizes, key=lambda s: s[0] * s[1])), rss_before_mb=before, peak_rss_mb=mem.peak(),
               pixels=int(sum(c.width * c.height for c in cams)))
    row["growth_between_passes_mb"] = row.pop("growth_second_half_mb")
    return row


def _big_f12_run(spec, mem):
    """F12 of a sphereflake through Blender's operator with the add-on's engine registered."""
    import gc  # noqa: PLC0415
    import sys  # noqa: PLC0415

    import bpy  # noqa: PLC0415

    from ilv_engine import blender  # noqa: PLC0415
    from ilv_engine.imageio import read_rgb  # noqa: PLC0415

    if ROOT not in sys.path:
        sys.path.insert(0, ROOT)
    from sample_scenes import common, sphere_flake  # noqa: PLC0415

    def f12(scene, path):
        scene.render.engine = "ILV_PREVIEW"
        scene.render.filepath, scene.render.use_file_extension = path, False
        scene.render.image_settings.file_format = "OPEN_EXR"
        scene.render.image_settings.color_depth = "32"
        t0 = time.perf_counter()
        bpy.ops.render.render(write_still=True)
        return time.perf_counter() - t0

    blender.register()
    try:
        res = spec["resolution"]
        with tempfile.TemporaryDirectory(prefix="ilv_bench_f12_") as tmp:
            # a first F12 of one sphere: the kernels are loaded (or compiled) before the measured F12
            warm_s = f12(sphere_flake.build(level=0, resolution=(8, 8)), os.path.join(tmp, "warm.exr"))
        bpy.ops.wm.read_factory_settings(use_empty=True)
        gc.collect()
        before = mem.start()
        t0 = time.perf_counter()
        scene = sphere_flake.build(level=spec["level"], resolution=(res, res), segments=spec.get("segments"),
                                   rings=spec.get("rings"))
        build_s, build_peak = time.perf_counter() - t0, mem.peak()
        props = scene.ilv_preview
        for key, value in spec.get("settings", {}).items():
            setattr(props, key, value)
        settings = {k: getattr(props, k) for k in ("method", "pixel_samples", "light_samples", "gather_m",
                                                   "gather_n")}
        triangles = sum(common.triangle_count(o) for o in scene.objects if o.type == "MESH")
        with tempfile.TemporaryDirectory(prefix="ilv_bench_f12_") as tmp:
            path = os.path.join(tmp, "f12.exr")
            rss_f12 = mem.start()
            f12_s = f12(scene, path)
            f12_peak = mem.peak()
            image = read_rgb(path)
        gc.collect()
        rss_after_f12 = mem.rss()
        bpy.ops.wm.read_factory_settings(use_empty=True)  # a file load: frees the last-F12 cache
        gc.collect()
        rss_after_load = mem.rss()
    finally:
        blender.unregister()
    return {"level": spec["level"], "segments": spec.get("segments"), "rings": spec.get("rings"),
            "triangles": triangles, "resolution": [res, res], "settings": settings,
            "warmup_f12_seconds": warm_s, "build_seconds": build_s, "f12_seconds": f12_s, "rss_before_mb": before, "build_peak_rss_mb": build_peak,
            "rss_before_f12_mb": rss_f12, "f12_peak_rss_mb": f12_peak, "rss_after_f12_mb": rss_after_f12,
            "rss_after_file_load_mb": rss_after_load, "held_after_f12_mb": rss_after_f12 - rss_after_load,
            "finite_share": float(np.isfinite(image).all(axis=-1).mean()), "mean": float(np.nanmean(image)),
            "image_shape": list(image.shape)}


RUNS = {"big_f12": _big_f12_run, "random_views": _random_views_run, "resize_storm": _resize_storm_run}


def fault_run(spec):
    """One long run of the faults part, in a fresh process (``--fault-run``)."""
    mem = Memory()
    baseline = mem.rss()
    row = RUNS[spec["kind"]](spec, mem)
    return {"rows": [row], "baseline_rss_mb": baseline, "process_peak_rss_mb": Memory.process_peak()}


# --------------------------------------------------------------------------- the part

def bench_faults(prof, log, tmp):
    """The long runs (a big F12, random views, a resize storm), a child process each (per method)."""
    from .scaling import _run_point  # noqa: PLC0415

    cfg = prof["faults"]
    out = {"memory_method": Memory().method + "; every run in a fresh process", "errors": []}
    specs = [("big_f12", dict(cfg["big_f12"], kind="big_f12"))]
    for kind in ("random_views", "resize_storm"):
        for method in cfg[kind]["methods"]:
            spec = {k: v for k, v in cfg[kind].items() if k != "methods"}
            specs.append((kind, dict(spec, kind=kind, method=method, rt_settings=prof.get("rt_settings", {}),
                                     ilv_settings=prof.get("ilv_settings", {}))))
    for kind, spec in specs:
        r = _run_point(spec, tmp, flag="--fault-run")
        if "error" in r:
            out["errors"].append(dict(r, part=kind))
            log(f"faults {kind}: FAILED {r['error']}")
            continue
        row = dict(r["rows"][0], process_seconds=r["seconds"], process_peak_rss_mb=r["process_peak_rss_mb"])
        out.setdefault(kind, []).append(row)
        if kind == "big_f12":
            log(f"faults big F12: {row['triangles']} triangles, build {row['build_seconds']:.1f} s, F12 "
                f"{row['f12_seconds']:.1f} s, peak {row['f12_peak_rss_mb']:.0f} MiB, held after "
                f"{row['held_after_f12_mb']:.0f} MiB")
        else:
            log(f"faults {kind} {row['method']}: {row['frames']} frames in {row['seconds']:.1f} s, median "
                f"{_ms(row['ms_median'])} ms, max {_ms(row['ms_max'])} ms, {row['nonfinite_frames']} not finite, "
                f"{row['exceptions']} exceptions, peak {row['peak_rss_mb']:.0f} MiB")
    return out


def _ms(v):
    return "-" if v is None else f"{v:.0f}"


def faults_markdown(data):
    """The faults part's lines of the summary ("" when it did not run)."""
    fa = data.get("faults")
    if not fa:
        return ""
    lines = ["", f"Fault runs (each in its own process; memory: {fa['memory_method']}):", ""]
    for row in fa.get("big_f12", []):
        lines.append(f"- F12 of {row['triangles']:,} triangles at {row['resolution'][0]} px ({row['settings']}): "
                     f"build {row['build_seconds']:.1f} s, F12 {row['f12_seconds']:.1f} s, peak RSS "
                     f"{row['f12_peak_rss_mb']:.0f} MiB, held after F12 {row['held_after_f12_mb']:.0f} MiB, "
                     f"finite {100 * row['finite_share']:.0f} %")
    if fa.get("random_views") or fa.get("resize_storm"):
        lines += ["", "| run | method | frames | seconds | median / p95 / max ms | not finite | exceptions | "
                  "peak RSS (MiB) | growth (MiB) |", "|---|---|---|---|---|---|---|---|---|"]
        for kind, growth in (("random_views", "growth_second_half_mb"), ("resize_storm", "growth_between_passes_mb")):
            for r in fa.get(kind, []):
                g = r.get(growth)
                lines.append(f"| {kind.replace('_', ' ')} | {r['method']} | {r['frames']} | {r['seconds']:.1f} | "
                             f"{_ms(r['ms_median'])} / {_ms(r['ms_p95'])} / {_ms(r['ms_max'])} | "
                             f"{r['nonfinite_frames']} | {r['exceptions']} | {r['peak_rss_mb']:.0f} | "
                             f"{'-' if g is None else f'{g:.0f}'} |")
    if fa["errors"]:
        lines += ["", "Failed runs: " + "; ".join(f"{e['part']}: {e['error']}" for e in fa["errors"])]
    return "\n".join(lines) + "\n"
