"""The benchmark suite: every figure of the project in one JSON, with charts and a summary table.

    python -m ilv_engine bench [--scenes cornell_box_1 ...] [--quick] [--out out/bench]
                               [--parts f12 orbit table1 scaling] [--f12-resolution N]
                               [--orbit-resolution N] [--reference-samples N]

Parts (all run by default; everything in this one process, one measurement after the other):

* ``f12``:    per scene, error against wall time of a whole image: the RT at a ladder of
  hemisphere resolutions (gather M x N), the ILV at a ladder of accuracy settings, Cycles (CPU)
  at 1..1024 samples with and without OpenImageDenoise, all against one cached Cycles reference.
  relMSE (eps 0.01) and HDR-FLIP.
* ``orbit``:  per scene, an orbit through the viewport session (``ViewportSession`` and
  ``orbit_cameras``, as ``python -m ilv_engine orbit`` runs it) for rt, rc and ilv, beside
  Cycles restarting at 1 sample on every frame (with and without OpenImageDenoise): per-frame
  milliseconds for every frame, per-frame error at every k-th frame (and the last one) against a
  cached Cycles reference of that frame's view.
* ``table1``: the paper's Table 1 from the orbit: first picture and next ones (median) for RT,
  RT + RC and RC + 5D ILV, with this machine's ratios beside the paper's, and the error of each.
* ``scaling``: frame time against resolution (Cornell Box 1), against triangles (sphere flake
  levels), against ILV records (the ``bench-query`` lookup), each with the peak resident memory of
  the measurement (VmHWM after resetting it through /proc/self/clear_refs; else the process-wide
  ru_maxrss, which never falls: the JSON says which).

Writes DIR/bench.json (every figure and the settings used), DIR/summary.md (the markdown summary,
also printed and stored in the JSON as ``summary_markdown``) and charts DIR/*.png and DIR/*.svg
(matplotlib, a development dependency imported only here, only when the charts are drawn).

``--quick`` shrinks every part to finish in a few minutes on a 2-core machine (small images, a
smaller Cycles reference, few points per curve); the JSON's ``settings`` say exactly what ran.
The hidden ``--tiny`` (or ILV_BENCH_TINY=1) shrinks it further for the test suite.
"""
from __future__ import annotations

import argparse
import copy
import hashlib
import json
import os
import platform
import resource
import shutil
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ALL_SCENES = ("cornell_box_1", "cornell_box_2", "sphere_flake_1", "sphere_flake_3")
PARTS = ("f12", "orbit", "table1", "scaling")
SCHEMA = 1

# The paper's Table 1 (Athlon 1.2 GHz, 512 x 512, seconds; see the shared notes). The paper gives
# RT + RC's next frames only; its first picture is the RT's.
PAPER_TABLE1 = {
    "cornell_box_1": {"rt_first": 46.0, "rt_next": 46.0, "rc_first": None, "rc_next": 13.0,
                      "ilv_first": 47.0, "ilv_next": 4.4},
    "cornell_box_2": {"rt_first": 200.0, "rt_next": 200.0, "rc_first": None, "rc_next": 11.0,
                      "ilv_first": 201.0, "ilv_next": 4.96},
    "sphere_flake_1": {"rt_first": 486.0, "rt_next": 486.0, "rc_first": None, "rc_next": 16.2,
                       "ilv_first": 487.0, "ilv_next": 10.7},
    "sphere_flake_3": {"rt_first": 1229.0, "rt_next": 1229.0, "rc_first": None, "rc_next": 20.3,
                       "ilv_first": 1231.0, "ilv_next": 15.4},
}

# RT ladder: 16 pixel samples, 4 light samples, hemisphere cells M x N (shared by a pixel's samples).
_RT_COMMON = {"pixel_samples": 16, "light_samples": 4}
# ILV ladder: (label, render settings, ILV cache settings).
_ILV_LADDER = [
    ("16x32 4spp", {"pixel_samples": 4, "light_samples": 4}, {"gather_m": 16, "gather_n": 32}),
    ("32x64 8spp", {"pixel_samples": 8, "light_samples": 8}, {"gather_m": 32, "gather_n": 64}),
    ("48x96 16spp", {"pixel_samples": 16, "light_samples": 16}, {"gather_m": 48, "gather_n": 96}),
    ("64x128 16spp r2", {"pixel_samples": 16, "light_samples": 16},
     {"gather_m": 64, "gather_n": 128, "min_radius_pixels": 2.0}),
]

PROFILES = {
    "full": {
        "scenes": list(ALL_SCENES),
        "f12": {"resolution": 256, "reference_samples": 2048,
                "rt": {"common": _RT_COMMON, "gathers": [[4, 8], [8, 16], [16, 32], [32, 32], [32, 64]]},
                "ilv": _ILV_LADDER,
                "cycles_samples": [1, 4, 16, 64, 256, 1024], "cycles_seed": 1},
        "orbit": {"resolution": 256, "frames": 40, "degrees": 20.0, "fraction": 0.08,
                  "reference_every": 8, "reference_samples": 1024, "rt_all_frames": False},
        "scaling": {"scene": "cornell_box_1", "resolutions": [256, 512, 768, 1024], "next_frames": 2,
                    "degrees_per_frame": 0.5,
                    "levels": [1, 2, 3, 4, 5], "level_resolution": 128,
                    "records": {"diffuse": [1000, 10000, 100000, 1000000], "glossy": [1000, 10000, 100000],
                                "directions": 100, "queries": 100000}},
    },
    "quick": {
        "scenes": list(ALL_SCENES),
        "f12": {"resolution": 48, "reference_samples": 1024,
                "rt": {"common": _RT_COMMON, "gathers": [[4, 8], [8, 16], [16, 32]]},
                "ilv": _ILV_LADDER[:2],
                "cycles_samples": [1, 4, 16, 64, 256], "cycles_seed": 1},
        "orbit": {"resolution": 48, "frames": 8, "degrees": 3.5, "fraction": 0.08,
                  "reference_every": 4, "reference_samples": 256, "rt_all_frames": False},
        "scaling": {"scene": "cornell_box_1", "resolutions": [128, 256], "next_frames": 2,
                    "degrees_per_frame": 0.5,
                    "levels": [1, 2, 3, 4], "level_resolution": 32,
                    "records": {"diffuse": [1000, 10000, 100000], "glossy": [1000, 10000],
                                "directions": 10, "queries": 20000}},
    },
    "tiny": {
        "scenes": ["cornell_box_1"],
        "f12": {"resolution": 24, "reference_samples": 64,
                "rt": {"common": {"pixel_samples": 4, "light_samples": 2}, "gathers": [[2, 4], [4, 8]]},
                "ilv": [("8x16 2spp", {"pixel_samples": 2, "light_samples": 2}, {"gather_m": 8, "gather_n": 16})],
                "cycles_samples": [1, 4], "cycles_seed": 1},
        "orbit": {"resolution": 24, "frames": 5, "degrees": 2.0, "fraction": 0.2,
                  "reference_every": 3, "reference_samples": 32, "rt_all_frames": False},
        "scaling": {"scene": "cornell_box_1", "resolutions": [16, 32], "next_frames": 1,
                    "degrees_per_frame": 0.5,
                    "levels": [1, 2], "level_resolution": 16,
                    "records": {"diffuse": [500, 2000], "glossy": [500], "directions": 4, "queries": 1000}},
        "rt_settings": {"pixel_samples": 1, "gather_m": 4, "gather_n": 8, "light_samples": 1},
        "ilv_settings": {"gather_m": 8, "gather_n": 16},
    },
}


# -- small helpers ------------------------------------------------------------------------------
class _Log:
    def __init__(self):
        self.t0 = time.perf_counter()

    def __call__(self, msg):
        print(f"[bench {time.perf_counter() - self.t0:7.1f} s] {msg}", file=sys.stderr, flush=True)


def _bpy():
    import bpy  # noqa: PLC0415

    return bpy


def _load(name, resolution):
    from .cli import load_scene  # noqa: PLC0415

    return load_scene(name, (resolution, resolution))


def _export():
    from .blender.export import export_scene  # noqa: PLC0415

    model = export_scene(_bpy().context.evaluated_depsgraph_get())
    if model.camera is None:
        raise SystemExit("the scene has no camera")
    return model


def _errors(img, ref):
    from .metrics import RELMSE_EPS, relmse  # noqa: PLC0415

    out = {"relmse": relmse(img, ref), "relmse_eps": RELMSE_EPS,
           "mean_ratio": float(np.mean(img[..., :3]) / max(float(np.mean(ref[..., :3])), 1e-12))}
    try:
        from .metrics import hdr_flip  # noqa: PLC0415

        out["flip"] = hdr_flip(img, ref)
    except ImportError:
        out["flip"] = None
    return out


class _Memory:
    """Peak resident memory of one measurement: VmHWM after a reset through /proc/self/clear_refs."""

    def __init__(self):
        self.method = "VmHWM after writing 5 to /proc/self/clear_refs (peak RSS of each measurement)"
        try:
            self.reset()
            if self._status("VmHWM") is None:
                raise OSError
            self.resettable = True
        except OSError:
            self.resettable = False
            self.method = "resource.getrusage(RUSAGE_SELF).ru_maxrss (process peak so far: never falls)"

    @staticmethod
    def _status(key):
        try:
            with open("/proc/self/status") as f:
                for line in f:
                    if line.startswith(key + ":"):
                        return int(line.split()[1]) / 1024.0  # kB -> MiB
        except OSError:
            return None
        return None

    def reset(self):
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")

    def start(self):
        if self.resettable:
            try:
                self.reset()
            except OSError:
                pass
        return self.rss()

    def rss(self):
        v = self._status("VmRSS")
        return v if v is not None else self.process_peak()

    def peak(self):
        if self.resettable:
            v = self._status("VmHWM")
            if v is not None:
                return v
        return self.process_peak()

    @staticmethod
    def process_peak():
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def _median(xs):
    return float(np.median(xs)) if len(xs) else None


def _mean(xs):
    xs = [x for x in xs if x is not None]
    return float(np.mean(xs)) if xs else None


def _set_camera(scene, camera):
    """Point the bpy scene's camera at ``camera`` (a scene.Camera with the scene camera's projection)."""
    from mathutils import Matrix  # noqa: PLC0415

    cam = scene.camera
    m = np.linalg.inv(camera.view_matrix)
    scale = cam.matrix_world.to_scale()
    cam.matrix_world = Matrix(m.tolist()) @ Matrix.Diagonal((scale[0], scale[1], scale[2], 1.0))
    _bpy().context.view_layer.update()


def _cycles(scene, tmp, samples, denoise=False, seed=0):
    """One Cycles render of the bpy scene as it is; (image, seconds of the whole operator call)."""
    from .imageio import read_rgb  # noqa: PLC0415
    from .blender.reference import render_cycles  # noqa: PLC0415

    path = os.path.join(tmp, f"cycles_{samples}_{int(denoise)}_{seed}.exr")
    stats = render_cycles(scene, path, samples=samples, denoise=denoise, seed=seed)
    img = read_rgb(path)
    os.remove(path)
    return img, stats["seconds"]


def check_oidn(tmp):
    """Is OpenImageDenoise in this bpy's Cycles? A 1-sample render with and without it must differ."""
    out = {"how": "scene.cycles.use_denoising = True, denoiser = 'OPENIMAGEDENOISE' on a 1-sample 32 px render "
                  "of cornell_box_1: available when the image differs from the same render without it"}
    try:
        scene = _load("cornell_box_1", 32)
        img, _ = _cycles(scene, tmp, 1, False, 1)
        dimg, _ = _cycles(scene, tmp, 1, True, 1)
        out["denoiser"] = scene.cycles.denoiser
        out["max_abs_change"] = float(np.max(np.abs(dimg - img)))
        out["available"] = out["max_abs_change"] > 1e-6
    except Exception as e:  # noqa: BLE001  (a wheel without OIDN: record it, keep going without)
        out.update(available=False, error=repr(e))
    return out


def _view_reference(name, scene, camera, samples, tmp):
    """Cycles reference of one orbit view, cached beside the F12 references (reference.CACHE)."""
    from .blender import reference  # noqa: PLC0415
    from .imageio import read_rgb  # noqa: PLC0415

    digest = hashlib.sha1(np.round(np.asarray(camera.view_matrix, np.float64), 6).tobytes()
                          + np.round(np.asarray(camera.projection_matrix, np.float64), 6).tobytes()).hexdigest()[:12]
    key = f"{name}_{camera.width}x{camera.height}_{samples}spp_seed0_view{digest}"
    exr, meta = os.path.join(reference.CACHE, key + ".exr"), os.path.join(reference.CACHE, key + ".json")
    cached = os.path.exists(exr) and os.path.exists(meta)
    if not cached:
        _set_camera(scene, camera)
        stats = reference.render_cycles(scene, exr + ".tmp.exr", samples=samples, seed=0)
        os.replace(exr + ".tmp.exr", exr)
        with open(meta, "w") as f:
            json.dump(stats, f)
    with open(meta) as f:
        stats = json.load(f)
    return read_rgb(exr), {"samples": samples, "seconds": stats.get("seconds"), "cached": cached, "key": key}


# -- F12: error against time -----------------------------------------------------------------------
def bench_f12(name, prof, log, tmp, oidn):
    from .blender import reference  # noqa: PLC0415
    from .cli import load_scene  # noqa: PLC0415
    from .ilv import ILVSettings  # noqa: PLC0415
    from .integrator import RenderContext  # noqa: PLC0415
    from .methods import render  # noqa: PLC0415
    from .settings import RenderSettings  # noqa: PLC0415

    cfg = prof["f12"]
    res, spp = cfg["resolution"], cfg["reference_samples"]
    key = f"{name}_{res}x{res}_{spp}spp_seed0"
    cached = os.path.exists(os.path.join(reference.CACHE, key + ".exr"))
    ref, ref_stats = reference.cached_reference(name, (res, res), spp, load_scene)
    log(f"{name} f12 reference {spp} spp ({'cached' if cached else 'rendered'}, {ref_stats.get('seconds', 0):.1f} s)")
    scene = _load(name, res)
    model = _export()
    curves = {"rt": [], "ilv": [], "cycles": [], "cycles_oidn": []}

    def run(method, st, ilv=None):
        ctx = RenderContext.build(model)
        t0 = time.perf_counter()
        result, _ = render(ctx, model.camera, st, method, ilv_settings=ilv)
        seconds = time.perf_counter() - t0
        point = {"seconds": seconds, "rays": result.stats.get("rays")}
        point.update(_errors(result.combined, ref))
        for k in ("records", "records_created", "mean_weight", "gather_rays"):
            if k in result.stats:
                point[k] = result.stats[k]
        return point

    for m, n in cfg["rt"]["gathers"]:
        st = RenderSettings(gather_m=m, gather_n=n, **cfg["rt"]["common"])
        p = run("rt", st)
        p.update({"label": f"{m}x{n}", "gather": [m, n], **cfg["rt"]["common"]})
        curves["rt"].append(p)
        log(f"{name} f12 rt {m}x{n}: {p['seconds']:.2f} s relMSE {p['relmse']:.4f}")
    for label, rs, ils in cfg["ilv"]:
        p = run("ilv", RenderSettings(**rs), ILVSettings(**ils))
        p.update({"label": label, "render_settings": dict(rs), "ilv_settings": dict(ils)})
        curves["ilv"].append(p)
        log(f"{name} f12 ilv {label}: {p['seconds']:.2f} s relMSE {p['relmse']:.4f} records {p.get('records')}")
    seed = cfg.get("cycles_seed", 1)  # not the reference's seed: its samples would be the reference's own
    for s in cfg["cycles_samples"]:
        img, sec = _cycles(scene, tmp, s, False, seed)
        curves["cycles"].append({"label": f"{s} spp", "samples": s, "seconds": sec, **_errors(img, ref)})
        if oidn.get("available"):
            dimg, dsec = _cycles(scene, tmp, s, True, seed)
            curves["cycles_oidn"].append({"label": f"{s} spp + OIDN", "samples": s, "seconds": dsec,
                                          **_errors(dimg, ref)})
        log(f"{name} f12 cycles {s} spp: {sec:.2f} s relMSE {curves['cycles'][-1]['relmse']:.4f}")
    if not oidn.get("available"):
        del curves["cycles_oidn"]
    return {"resolution": [res, res], "triangles": model.triangle_count,
            "reference": {"renderer": "cycles", "device": "CPU", "samples": spp, "seed": 0,
                          "seconds": ref_stats.get("seconds"), "cached": cached, "key": key,
                          "denoise": False, "adaptive_sampling": False},
            "cycles_seed": seed, "curves": curves}


# -- orbit: per-frame time and error ---------------------------------------------------------------
def _reference_frames(frames, every):
    return sorted(set(range(0, frames, max(1, every))) | {frames - 1})


def bench_orbit(name, prof, log, tmp, oidn):
    from .ilv import ILVSettings  # noqa: PLC0415
    from .session import ViewportSession, orbit_cameras  # noqa: PLC0415
    from .settings import RenderSettings  # noqa: PLC0415

    cfg = prof["orbit"]
    res, frames = cfg["resolution"], cfg["frames"]
    scene = _load(name, res)
    model = _export()
    cams = orbit_cameras(model.camera, model, frames, cfg["degrees"])
    ref_frames = _reference_frames(frames, cfg["reference_every"])
    refs, ref_meta = {}, []
    for k in ref_frames:
        refs[k], meta = _view_reference(name, scene, cams[k], cfg["reference_samples"], tmp)
        ref_meta.append({"frame": k, **meta})
    log(f"{name} orbit references at frames {ref_frames} ({cfg['reference_samples']} spp, "
        f"{sum(not m['cached'] for m in ref_meta)} rendered)")
    st = RenderSettings(**prof.get("rt_settings", {}))
    ilv = ILVSettings(**prof.get("ilv_settings", {}))
    curves = {}
    # an RT frame does not depend on the ones before it: the RT runs the first two frames and the reference ones
    rt_frames = list(range(frames)) if cfg.get("rt_all_frames") else sorted(set(ref_frames) | {0, min(1, frames - 1)})
    for method in ("rt", "rc", "ilv"):
        session = ViewportSession(model, st, method, ilv, fraction=cfg["fraction"], seed=0)
        pts = []
        for k, cam in enumerate(cams):
            if method == "rt" and k not in rt_frames:
                continue
            r = session.step(cam)
            p = {"frame": k, "ms": r.stats["ms"], "pixels": r.stats["pixels"]}
            if "records" in r.stats:
                p.update(records=r.stats["records"], records_created=r.stats["records_created"])
            if k in refs:
                p.update(_errors(np.array(r.image, copy=True), refs[k]))
            pts.append(p)
        session.close()
        curves[method] = pts
        log(f"{name} orbit {method}: first {pts[0]['ms']:.0f} ms, next median "
            f"{_median([p['ms'] for p in pts[1:]]) or 0:.0f} ms")
    variants = [("cycles_1spp", False)] + ([("cycles_1spp_oidn", True)] if oidn.get("available") else [])
    for label, denoise in variants:
        pts = []
        for k, cam in enumerate(cams):
            _set_camera(scene, cam)
            img, sec = _cycles(scene, tmp, 1, denoise, seed=k + 1)
            p = {"frame": k, "ms": 1000 * sec, "pixels": res * res}
            if k in refs:
                p.update(_errors(img, refs[k]))
            pts.append(p)
        curves[label] = pts
        log(f"{name} orbit {label}: median {_median([p['ms'] for p in pts]):.0f} ms")
    return {"resolution": [res, res], "frames": frames, "degrees": cfg["degrees"], "fraction": cfg["fraction"],
            "rt_frames": rt_frames, "render_settings": st.as_dict(),
            "ilv_settings": prof.get("ilv_settings", {}) or "defaults",
            "reference": {"renderer": "cycles", "samples": cfg["reference_samples"], "seed": 0,
                          "every": cfg["reference_every"], "frames": ref_frames, "views": ref_meta},
            "cycles_note": "a fresh 1-sample render of each frame's view (seed = frame + 1), whole operator call",
            "curves": curves}


# -- Table 1 ---------------------------------------------------------------------------------------
def table1_row(name, orbit):
    c = orbit["curves"]
    row = {"scene": name, "resolution": orbit["resolution"], "frames": orbit["frames"], "degrees": orbit["degrees"],
           "fraction": orbit["fraction"]}
    for m in ("rt", "rc", "ilv", "cycles_1spp", "cycles_1spp_oidn"):
        if m not in c:
            continue
        pts = c[m]
        row[m] = {"first_s": pts[0]["ms"] / 1000, "next_s": _median([p["ms"] for p in pts[1:]]) / 1000
                  if len(pts) > 1 else None,
                  "relmse_first": pts[0].get("relmse"),
                  "relmse_next": _mean([p.get("relmse") for p in pts[1:]]),
                  "flip_first": pts[0].get("flip"), "flip_next": _mean([p.get("flip") for p in pts[1:]])}
    nxt = {m: row[m]["next_s"] for m in ("rt", "rc", "ilv") if m in row}
    row["ratios"] = {"rt_over_ilv_next": nxt["rt"] / nxt["ilv"], "rc_over_ilv_next": nxt["rc"] / nxt["ilv"],
                     "rt_over_ilv_first": row["rt"]["first_s"] / row["ilv"]["first_s"]}
    if "cycles_1spp" in row:
        row["ratios"]["ilv_next_over_cycles_1spp"] = nxt["ilv"] / row["cycles_1spp"]["next_s"]
    paper = PAPER_TABLE1.get(name)
    if paper:
        row["paper"] = dict(paper, rt_over_ilv_next=paper["rt_next"] / paper["ilv_next"],
                            rc_over_ilv_next=paper["rc_next"] / paper["ilv_next"],
                            rt_over_ilv_first=paper["rt_first"] / paper["ilv_first"],
                            resolution=[512, 512], machine="Athlon 1.2 GHz")
    row["error_note"] = ("relmse_next / flip_next: mean over the orbit's reference frames after the first "
                         "(relMSE eps 0.01, HDR-FLIP)")
    return row


# -- scaling ---------------------------------------------------------------------------------------
def _session_times(model, method, st, ilv, frames, deg_per_frame, fraction):
    from .session import ViewportSession, orbit_cameras  # noqa: PLC0415

    cams = orbit_cameras(model.camera, model, frames, deg_per_frame * (frames - 1))
    session = ViewportSession(model, st, method, ilv, fraction=fraction, seed=0)
    out = []
    for cam in cams:
        r = session.step(cam)
        out.append(r.stats)
    session.close()
    return out


def _methods_rows(model, spec, base, mem):
    """RT (one frame: its frames all cost the same), RC and ILV (first picture and next ones) on ``model``."""
    from .ilv import ILVSettings  # noqa: PLC0415
    from .settings import RenderSettings  # noqa: PLC0415

    st = RenderSettings(**spec["rt_settings"])
    ilv = ILVSettings(**spec["ilv_settings"])
    rows = []
    for method in spec.get("methods", ("rt", "rc", "ilv")):
        before = mem.start()
        frames = _session_times(model, method, st, ilv, 1 if method == "rt" else 1 + spec["next_frames"],
                                spec["degrees_per_frame"], spec["fraction"])
        row = dict(base, method=method, first_ms=frames[0]["ms"],
                   next_ms=_median([f["ms"] for f in frames[1:]]) if len(frames) > 1 else frames[0]["ms"],
                   rss_before_mb=before, peak_rss_mb=mem.peak())
        row["growth_mb"] = row["peak_rss_mb"] - before
        if "records" in frames[-1]:
            row["records"] = frames[-1]["records"]
        rows.append(row)
    return rows


def scaling_point(spec):
    """One point of the scaling part, run in a fresh process (``--scaling-point``) so that its memory is its own."""
    from .integrator import RenderContext  # noqa: PLC0415

    mem = _Memory()
    baseline = mem.rss()
    kind = spec["kind"]
    if kind == "resolution":
        r = spec["resolution"]
        _load(spec["scene"], r)
        rows = _methods_rows(_export(), spec, {"resolution": r, "pixels": r * r}, mem)
    elif kind == "level":
        if ROOT not in sys.path:
            sys.path.insert(0, ROOT)
        from sample_scenes import sphere_flake  # noqa: PLC0415

        res = spec["resolution"]
        before = mem.start()
        t0 = time.perf_counter()
        sphere_flake.build(level=spec["level"], resolution=(res, res))
        t_build = time.perf_counter() - t0
        t0 = time.perf_counter()
        model = _export()
        t_export = time.perf_counter() - t0
        t0 = time.perf_counter()
        RenderContext.build(model)
        t_ctx = time.perf_counter() - t0
        base = {"level": spec["level"], "triangles": model.triangle_count, "resolution": res, "pixels": res * res,
                "build_seconds": t_build, "export_seconds": t_export, "context_seconds": t_ctx,
                "scene_rss_before_mb": before, "scene_peak_rss_mb": mem.peak()}
        rows = _methods_rows(model, spec, base, mem)
    elif kind == "records":
        from .bench_query import run as query_run  # noqa: PLC0415

        before = mem.start()
        row = query_run(records=(spec["records"],), directions=(spec["directions"],), queries=spec["queries"],
                        kinds=(spec["material"],))[0]
        row.update(rss_before_mb=before, peak_rss_mb=mem.peak())
        row["growth_mb"] = row["peak_rss_mb"] - before
        rows = [row]
    else:
        raise ValueError(f"unknown scaling point {kind!r}")
    return {"rows": rows, "baseline_rss_mb": baseline, "process_peak_rss_mb": _Memory.process_peak()}


def _run_point(spec, tmp):
    """``scaling_point(spec)`` in a child ``python -m ilv_engine bench --scaling-point``; its result or an error."""
    import subprocess  # noqa: PLC0415

    fd, path = tempfile.mkstemp(suffix=".json", dir=tmp)
    os.close(fd)
    cmd = [sys.executable, "-m", "ilv_engine", "bench", "--scaling-point", json.dumps(spec), "--result", path]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        return {"error": f"exit {proc.returncode}: {proc.stderr.strip().splitlines()[-1:] or ''}",
                "spec": spec, "seconds": seconds}
    with open(path) as f:
        out = json.load(f)
    out["seconds"] = seconds
    return out


def bench_scaling(prof, log, tmp):
    cfg = prof["scaling"]
    common = {"rt_settings": prof.get("rt_settings", {}), "ilv_settings": prof.get("ilv_settings", {}),
              "fraction": prof["orbit"]["fraction"], "next_frames": cfg["next_frames"],
              "degrees_per_frame": cfg["degrees_per_frame"]}
    out = {"memory_method": _Memory().method + "; every (point, method) runs in a fresh process; growth_mb = peak - "
                                               "RSS before the measurement (after the scene is built and exported)",
           "process": "one `python -m ilv_engine bench --scaling-point` child per point and method", "errors": []}

    def collect(part, specs, describe):
        pts, procs = [], []
        for spec in specs:
            r = _run_point(dict(common, **spec), tmp)
            if "error" in r:
                out["errors"].append(dict(r, part=part))
                log(f"scaling {part} {spec}: FAILED {r['error']}")
                continue
            pts += r["rows"]
            procs.append({k: v for k, v in r.items() if k != "rows"} | {"spec": spec})
            log(f"scaling {part} {describe(r['rows'])} ({r['seconds']:.0f} s)")
        return pts, procs

    methods = ("rt", "rc", "ilv")  # one process each: each method's memory is its own
    pts, procs = collect("resolution", [{"kind": "resolution", "scene": cfg["scene"], "resolution": r, "methods": [m]}
                                        for r in cfg["resolutions"] for m in methods],
                         lambda rows: f"{rows[0]['resolution']} px: " + ", ".join(
                             f"{x['method']} {x['first_ms']:.0f}/{x['next_ms']:.0f} ms +{x['growth_mb']:.0f} MiB"
                             for x in rows))
    out["resolution"] = {"scene": cfg["scene"], "next_frames": cfg["next_frames"], "fraction": common["fraction"],
                         "settings": "F12 defaults (RenderSettings(), ILVSettings())" if not common["rt_settings"]
                         else {"render": common["rt_settings"], "ilv": common["ilv_settings"]},
                         "points": pts, "processes": procs}
    pts, procs = collect("triangles", [{"kind": "level", "level": lv, "resolution": cfg["level_resolution"],
                                        "methods": [m]} for lv in cfg["levels"] for m in methods],
                         lambda rows: f"level {rows[0]['level']} ({rows[0]['triangles']} triangles): " + ", ".join(
                             f"{x['method']} {x['first_ms']:.0f}/{x['next_ms']:.0f} ms +{x['growth_mb']:.0f} MiB"
                             for x in rows))
    out["triangles"] = {"scene": "sphere_flake (level parameter of sample_scenes/sphere_flake.py build())",
                        "resolution": cfg["level_resolution"], "next_frames": cfg["next_frames"], "points": pts,
                        "processes": procs}
    rc = cfg["records"]
    specs = ([{"kind": "records", "material": "diffuse", "records": n, "directions": 1, "queries": rc["queries"]}
              for n in rc["diffuse"]]
             + [{"kind": "records", "material": "glossy", "records": n, "directions": rc["directions"],
                 "queries": rc["queries"]} for n in rc["glossy"]])
    pts, procs = collect("records", specs, lambda rows: f"{rows[0]['kind']} {rows[0]['records']}: "
                         f"{rows[0]['us_per_query']:.2f} us/query, insert {rows[0]['insert_seconds']:.2f} s, "
                         f"+{rows[0]['growth_mb']:.0f} MiB")
    out["records"] = {"what": "ilv_engine.bench_query: one batched ILVCache.lookup of `queries` points",
                      "queries": rc["queries"], "points": pts, "processes": procs}
    mpts = []
    for part in ("resolution", "triangles"):
        for p in out[part]["points"]:
            mpts.append({"part": part, "x": p["resolution"] if part == "resolution" else p["triangles"],
                         "method": p["method"], "peak_rss_mb": p["peak_rss_mb"], "growth_mb": p["growth_mb"]})
    for p in out["records"]["points"]:
        mpts.append({"part": "records", "x": p["records"], "method": p["kind"], "peak_rss_mb": p["peak_rss_mb"],
                     "growth_mb": p["growth_mb"]})
    out["memory"] = {"method": out["memory_method"], "points": mpts}
    return out


# -- charts ----------------------------------------------------------------------------------------
STYLE = {"rt": ("tab:blue", "o"), "rc": ("tab:orange", "s"), "ilv": ("tab:green", "^"),
         "cycles": ("tab:gray", "x"), "cycles_oidn": ("tab:purple", "D"),
         "cycles_1spp": ("tab:gray", "x"), "cycles_1spp_oidn": ("tab:purple", "D"),
         "diffuse": ("tab:brown", "o"), "glossy": ("tab:pink", "s")}


def _plt():
    import matplotlib  # noqa: PLC0415  (development dependency: only the benchmark draws)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    return plt


def _save(fig, out, stem):
    paths = []
    for ext in ("png", "svg"):
        p = os.path.join(out, f"{stem}.{ext}")
        fig.savefig(p, dpi=110, bbox_inches="tight")
        paths.append(p)
    return paths


def _pos(v):
    return v is not None and np.isfinite(v) and v > 0


def chart_f12(name, f12, out):
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6), layout="constrained")
    for ax, metric, title in ((axes[0], "relmse", "relMSE (eps 0.01)"), (axes[1], "flip", "HDR-FLIP")):
        for curve, pts in f12["curves"].items():
            xy = [(p["seconds"], p[metric], p["label"]) for p in pts if _pos(p.get(metric)) and _pos(p["seconds"])]
            if not xy:
                continue
            c, mk = STYLE.get(curve, ("k", "o"))
            ax.plot([a for a, _, _ in xy], [b for _, b, _ in xy], marker=mk, color=c, label=curve)
            for a, b, lab in xy:
                ax.annotate(lab.replace(" + OIDN", ""), (a, b), fontsize=6, xytext=(3, 3), textcoords="offset points")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel(title)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    r = f12["resolution"]
    fig.suptitle(f"{name} F12 {r[0]}x{r[1]}: error vs time (reference Cycles {f12['reference']['samples']} spp)")
    paths = _save(fig, out, f"f12_{name}")
    plt.close(fig)
    return paths


def chart_orbit(name, orbit, out):
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.6), layout="constrained")
    for curve, pts in orbit["curves"].items():
        c, mk = STYLE.get(curve, ("k", "o"))
        axes[0].plot([p["frame"] for p in pts], [p["ms"] for p in pts], marker=mk, ms=3, color=c, label=curve)
        for ax, metric in ((axes[1], "relmse"), (axes[2], "flip")):
            xy = [(p["frame"], p[metric]) for p in pts if _pos(p.get(metric))]
            if xy:
                ax.plot([a for a, _ in xy], [b for _, b in xy], marker=mk, color=c, label=curve)
    for ax, lab in zip(axes, ("ms per frame", "relMSE (eps 0.01) vs Cycles view reference", "HDR-FLIP")):
        ax.set_yscale("log")
        ax.set_xlabel("frame")
        ax.set_ylabel(lab)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    r = orbit["resolution"]
    fig.suptitle(f"{name} orbit {r[0]}x{r[1]}, {orbit['degrees']} degrees in {orbit['frames']} frames "
                 f"(errors at frames {orbit['reference']['frames']})")
    paths = _save(fig, out, f"orbit_{name}")
    plt.close(fig)
    return paths


def chart_scaling(sc, out):
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(16, 9), layout="constrained")
    for col, part, xkey, xlabel in ((0, "resolution", "pixels", "pixels"), (1, "triangles", "triangles", "triangles")):
        pts = sc[part]["points"]
        for method in ("rt", "rc", "ilv"):
            sel = [p for p in pts if p["method"] == method]
            if not sel:
                continue
            c, mk = STYLE[method]
            axes[0, col].plot([p[xkey] for p in sel], [p["next_ms"] for p in sel], marker=mk, color=c,
                              label=f"{method} next frame" if method != "rt" else "rt frame")
            if method != "rt":  # RT frames all cost the same: one is measured
                axes[0, col].plot([p[xkey] for p in sel], [p["first_ms"] for p in sel], marker=mk, color=c, ls=":",
                                  label=f"{method} first frame")
            axes[1, col].plot([p[xkey] for p in sel], [p["growth_mb"] for p in sel], marker=mk, color=c,
                              label=method)
        axes[0, col].set_ylabel("ms per frame")
        axes[0, col].set_title(f"frame time vs {part}")
        axes[1, col].set_ylabel("peak RSS growth (MiB)")
        for ax in (axes[0, col], axes[1, col]):
            ax.set_xscale("log")
            ax.set_xlabel(xlabel)
    rp = sc["records"]["points"]
    for kind in ("diffuse", "glossy"):
        sel = [p for p in rp if p["kind"] == kind]
        if not sel:
            continue
        c, mk = STYLE[kind]
        lab = kind + (f" ({sel[0]['directions']} directions)" if kind == "glossy" else "")
        axes[0, 2].plot([p["records"] for p in sel], [p["us_per_query"] for p in sel], marker=mk, color=c, label=lab)
        axes[1, 2].plot([p["records"] for p in sel], [p["growth_mb"] for p in sel], marker=mk, color=c, label=lab)
    axes[0, 2].set_ylabel("us per query")
    axes[0, 2].set_title("ILV lookup vs records")
    axes[1, 2].set_ylabel("peak RSS growth (MiB)")
    for ax in (axes[0, 2], axes[1, 2]):
        ax.set_xscale("log")
        ax.set_xlabel("records")
    for ax in axes[0]:
        ax.set_yscale("log")
    for ax in axes.ravel():
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"scaling (memory: {sc['memory_method'].split(' (')[0]})")
    paths = _save(fig, out, "scaling")
    plt.close(fig)
    return paths


# -- summary ---------------------------------------------------------------------------------------
def _f(v, fmt="{:.4f}"):
    return "-" if v is None else fmt.format(v)


def _t(seconds):
    if seconds is None:
        return "-"
    if seconds >= 60:
        return f"{seconds / 60:.1f} min"
    if seconds >= 1:
        return f"{seconds:.2f} s"
    return f"{1000 * seconds:.0f} ms"


def summary_markdown(data):
    """The markdown summary of a bench result (what the README can paste)."""
    s = data["settings"]
    lines = [f"Benchmark `python -m ilv_engine bench{' --quick' if data['mode'] == 'quick' else ''}` "
             f"({data['mode']} mode, {data['machine']['cpus']} cores, {_t(data['seconds'])} in all). "
             "relMSE with eps 0.01 and HDR-FLIP against Cycles CPU references (no denoising, no adaptive sampling); "
             "OpenImageDenoise: " + ("available" if data["oidn"].get("available") else
                                     f"not available ({data['oidn'].get('error', 'no change')})") + "."]
    if data.get("partial"):
        lines[0] += " **Partial**: the run had not finished when this was written."
    scenes = data["scenes"]
    if any("f12" in v for v in scenes.values()):
        f = s["f12"]
        lines += ["", f"F12, {f['resolution']} x {f['resolution']}, reference Cycles {f['reference_samples']} spp; "
                  f"RT {f['rt']['common']['pixel_samples']} spp at M x N cells; Cycles N spp (+ OIDN):", "",
                  "| scene | method | settings | seconds | relMSE | HDR-FLIP |", "|---|---|---|---|---|---|"]
        for name, v in scenes.items():
            if "f12" not in v:
                continue
            c = v["f12"]["curves"]
            for m in ("rt", "ilv"):
                for p in c[m]:
                    lines.append(f"| {name} | {m} | {p['label']} | {_t(p['seconds'])} | {_f(p['relmse'])} | "
                                 f"{_f(p.get('flip'), '{:.3f}')} |")
            den = {p["samples"]: p for p in c.get("cycles_oidn", [])}
            for p in c["cycles"]:
                d = den.get(p["samples"])
                if d:
                    lines.append(f"| {name} | cycles | {p['label']} (+ OIDN) | {_t(p['seconds'])} "
                                 f"({_t(d['seconds'])}) | "
                                 f"{_f(p['relmse'])} ({_f(d['relmse'])}) | {_f(p.get('flip'), '{:.3f}')} "
                                 f"({_f(d.get('flip'), '{:.3f}')}) |")
                else:
                    lines.append(f"| {name} | cycles | {p['label']} | {_t(p['seconds'])} | {_f(p['relmse'])} | "
                                 f"{_f(p.get('flip'), '{:.3f}')} |")
    if data.get("table1"):
        o = s["orbit"]
        lines += ["", f"Table 1 on this machine: orbits of {o['degrees']} degrees in {o['frames']} frames, "
                  f"{o['resolution']} x {o['resolution']}, {100 * o['fraction']:.0f} % of the pixels a frame; "
                  f"first picture / next ones (median); error = mean relMSE over the next frames' reference views "
                  f"(frames {', '.join(map(str, _reference_frames(o['frames'], o['reference_every'])))}: "
                  f"every {o['reference_every']} frames and the last; Cycles {o['reference_samples']} spp). "
                  "Paper: Athlon 1.2 GHz, 512 x 512.", "",
                  "| scene | RT | RT + RC | RC + 5D ILV | Cycles 1 spp / frame | RT / ILV next (paper) | "
                  "RC / ILV next (paper) | relMSE RT / RC / ILV / Cycles 1 spp |", "|---|---|---|---|---|---|---|---|"]
        for r in data["table1"]:
            p = r.get("paper", {})
            cyc = r.get("cycles_1spp", {})
            lines.append(
                f"| {r['scene']} | {_t(r['rt']['first_s'])} / {_t(r['rt']['next_s'])} | "
                f"{_t(r['rc']['first_s'])} / {_t(r['rc']['next_s'])} | {_t(r['ilv']['first_s'])} / "
                f"{_t(r['ilv']['next_s'])} | {_t(cyc.get('next_s'))} | {r['ratios']['rt_over_ilv_next']:.1f}x "
                f"({_f(p.get('rt_over_ilv_next'), '{:.1f}x')}) | {r['ratios']['rc_over_ilv_next']:.2f}x "
                f"({_f(p.get('rc_over_ilv_next'), '{:.2f}x')}) | {_f(r['rt']['relmse_next'], '{:.3f}')} / "
                f"{_f(r['rc']['relmse_next'], '{:.3f}')} / {_f(r['ilv']['relmse_next'], '{:.3f}')} / "
                f"{_f(cyc.get('relmse_next'), '{:.3f}')} |")
    sc = data.get("scaling")
    if sc:
        sset = sc["resolution"].get("settings")
        sset = sset if isinstance(sset, str) else "settings " + json.dumps(sset)
        lines += ["", f"Scaling (frame times of the viewport session, {sset}; "
                  f"first picture / next ones, {100 * sc['resolution']['fraction']:.0f} % of the pixels a frame; "
                  f"memory: {sc['memory_method']}):", "",
                  "| axis | value | RT frame | RC first / next | ILV first / next | ILV records | "
                  "peak RSS RT / RC / ILV (MiB) | growth RT / RC / ILV (MiB) |", "|---|---|---|---|---|---|---|---|"]
        for part, key in (("resolution", "resolution"), ("triangles", "triangles")):
            by = {}
            for p in sc[part]["points"]:
                by.setdefault(p[key], {})[p["method"]] = p
            for x, m in by.items():
                def g(method, field, scale=1.0, fmt=None):
                    v = m.get(method, {}).get(field)
                    return "-" if v is None else (fmt.format(v) if fmt else _t(v * scale))
                any_row = next(iter(m.values()))
                extra = f" (level {any_row['level']})" if part == "triangles" else f" x {x}"
                lines.append(
                    f"| {part} | {x}{extra} | {g('rt', 'first_ms', 1e-3)} | {g('rc', 'first_ms', 1e-3)} / "
                    f"{g('rc', 'next_ms', 1e-3)} | {g('ilv', 'first_ms', 1e-3)} / {g('ilv', 'next_ms', 1e-3)} | "
                    f"{g('ilv', 'records', fmt='{}')} | " + " / ".join(g(k, "peak_rss_mb", fmt="{:.0f}") for k in
                                                                       ("rt", "rc", "ilv"))
                    + " | " + " / ".join(g(k, "growth_mb", fmt="{:.0f}") for k in ("rt", "rc", "ilv")) + " |")
        lines += ["", f"ILV lookup against records ({sc['records']['queries']} queries in one batch):", "",
                  "| material | records | directions | us / query | insert s | peak RSS (MiB) | growth (MiB) |",
                  "|---|---|---|---|---|---|---|"]
        for p in sc["records"]["points"]:
            lines.append(f"| {p['kind']} | {p['records']} | {p['directions']} | {p['us_per_query']:.2f} | "
                         f"{p['insert_seconds']:.2f} | {p['peak_rss_mb']:.0f} | {p['growth_mb']:.0f} |")
    return "\n".join(lines) + "\n"


# -- driver ----------------------------------------------------------------------------------------
def _profile(args):
    mode = "tiny" if (args.tiny or os.environ.get("ILV_BENCH_TINY") == "1") else ("quick" if args.quick else "full")
    prof = copy.deepcopy(PROFILES[mode])
    if args.scenes:
        unknown = [s for s in args.scenes if s not in ALL_SCENES]
        if unknown:
            raise SystemExit(f"unknown scene(s) {', '.join(unknown)}: choose from {', '.join(ALL_SCENES)}")
        prof["scenes"] = list(args.scenes)
    if args.f12_resolution:
        prof["f12"]["resolution"] = args.f12_resolution
    if args.orbit_resolution:
        prof["orbit"]["resolution"] = args.orbit_resolution
    if args.reference_samples:
        prof["f12"]["reference_samples"] = args.reference_samples
    prof["parts"] = [p for p in PARTS if p in (args.parts or PARTS)]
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
    if prof["f12"]["reference_samples"] < 2048:
        notes.append(f"{mode} mode: the F12 reference has {prof['f12']['reference_samples']} spp (< 2048), so its "
                     "own noise floors the errors of the best images")
    o = prof["orbit"]
    notes.append(f"orbit errors only at frames {_reference_frames(o['frames'], o['reference_every'])} (every "
                 f"{o['reference_every']} frames and the last), each against a Cycles {o['reference_samples']} spp "
                 "render of that frame's view")
    if not o.get("rt_all_frames"):
        notes.append("the orbit's RT (whose frames do not depend on each other) runs frames 0, 1 and the "
                     "reference frames only")
    notes.append("Cycles times are whole bpy.ops.render.render calls (scene sync included), CPU, threads AUTO; "
                 f"the other methods' are the render calls only; {os.cpu_count()} cores, load average at the start "
                 f"{data['machine']['load_average_start'][0]:.1f}")
    data["process_peak_rss_mb"] = _Memory.process_peak()
    data["machine"]["load_average_end"] = list(os.getloadavg())
    try:
        for name, v in data["scenes"].items():
            if "f12" in v:
                data["charts"] += chart_f12(name, v["f12"], out)
            if "orbit" in v:
                data["charts"] += chart_orbit(name, v["orbit"], out)
        if "scaling" in data:
            data["charts"] += chart_scaling(data["scaling"], out)
    except ImportError as e:
        data["charts_error"] = f"matplotlib is needed for the charts: {e}"
    data["charts"] = [os.path.relpath(p, out) for p in data["charts"]]
    data["summary_markdown"] = summary_markdown(data)
    with open(os.path.join(out, "bench.json"), "w") as f:
        json.dump(data, f, indent=1, default=float)
        f.write("\n")
    with open(os.path.join(out, "summary.md"), "w") as f:
        f.write(data["summary_markdown"])


def run(args):
    mode, prof = _profile(args)
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    log = _Log()
    tmp = tempfile.mkdtemp(prefix="ilv_bench_")
    bpy = _bpy()
    t_start = time.perf_counter()
    data = {"schema": SCHEMA, "mode": mode, "settings": prof, "started": time.strftime("%Y-%m-%d %H:%M:%S"),
            "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
                        "bpy": bpy.app.version_string, "load_average_start": list(os.getloadavg())},
            "scenes": {}, "table1": [], "charts": []}
    try:
        oidn = data["oidn"] = check_oidn(tmp)
        log(f"OpenImageDenoise available: {oidn['available']}")
        for name in prof["scenes"]:
            entry = data["scenes"].setdefault(name, {})
            if "f12" in prof["parts"]:
                entry["f12"] = bench_f12(name, prof, log, tmp, oidn)
            if "orbit" in prof["parts"]:
                entry["orbit"] = bench_orbit(name, prof, log, tmp, oidn)
            if "table1" in prof["parts"]:
                data["table1"].append(table1_row(name, entry["orbit"]))
            # what is measured so far, in case a long run is cut off (``partial`` says so)
            _write_outputs(data, prof, mode, out, t_start, partial=True)
        if "scaling" in prof["parts"]:
            data["scaling"] = bench_scaling(prof, log, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    _write_outputs(data, prof, mode, out, t_start, partial=False)
    log(f"wrote {os.path.join(out, 'bench.json')}, summary.md and {len(data['charts'])} charts")
    return data


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m ilv_engine bench", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", nargs="+", metavar="SCENE", help=f"default: all of {', '.join(ALL_SCENES)}")
    p.add_argument("--quick", action="store_true", help="small images, few points: a few minutes on 2 cores")
    p.add_argument("--tiny", action="store_true", help=argparse.SUPPRESS)  # the test suite's size
    p.add_argument("--out", default=os.path.join(ROOT, "out", "bench"), help="output folder (default out/bench)")
    p.add_argument("--parts", nargs="+", choices=PARTS, help="only these parts (table1 needs orbit)")
    p.add_argument("--f12-resolution", type=int, metavar="N", help="square size of the F12 part")
    p.add_argument("--orbit-resolution", type=int, metavar="N", help="square size of the orbit / Table 1 part")
    p.add_argument("--reference-samples", type=int, metavar="N", help="samples of the F12 Cycles reference")
    p.add_argument("--scaling-point", help=argparse.SUPPRESS)  # a child process: one scaling measurement
    p.add_argument("--result", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.scaling_point:
        result = scaling_point(json.loads(args.scaling_point))
        with open(args.result, "w") as f:
            json.dump(result, f, default=float)
        return 0
    data = run(args)
    print(data["summary_markdown"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
