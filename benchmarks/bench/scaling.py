"""The scaling part: frame time and peak memory against resolution, triangles (sphere flake levels) and
ILV records (the ``benchmarks/bench_query.py`` lookup), and the cost of one image-texture lookup
(``textures.images.lookup``). Every (point, method) runs in a fresh child process
(``--scaling-point``), so that its peak resident memory is its own.
"""
from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from benchmarks.bench_query import run as query_run
from ilv_engine.ilv import ILVSettings
from ilv_engine.integrator import RenderContext
from ilv_engine.camera import orbit_cameras
from ilv_engine.session import ViewportSession
from ilv_engine.settings import RenderSettings
from ilv_engine.textures.images import ImageTexture, lookup

from .common import ROOT, Memory, export, load, median


def _session_times(model, method, st, ilv, frames, deg_per_frame, fraction):
    """The stats of each frame of a short orbit through a fresh viewport session."""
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
    st = RenderSettings(**spec["rt_settings"])
    ilv = ILVSettings(**spec["ilv_settings"])
    rows = []
    for method in spec.get("methods", ("rt", "rc", "ilv")):
        before = mem.start()
        frames = _session_times(model, method, st, ilv, 1 if method == "rt" else 1 + spec["next_frames"],
                                spec["degrees_per_frame"], spec["fraction"])
        row = dict(base, method=method, first_ms=frames[0]["ms"],
                   next_ms=median([f["ms"] for f in frames[1:]]) if len(frames) > 1 else frames[0]["ms"],
                   rss_before_mb=before, peak_rss_mb=mem.peak())
        row["growth_mb"] = row["peak_rss_mb"] - before
        if "records" in frames[-1]:
            row["records"] = frames[-1]["records"]
        rows.append(row)
    return rows


TEXTURE_INTERPOLATIONS = ("Closest", "Linear", "Cubic")


def texture_lookups(size, lookups, repeats=3, seed=0):
    """Nanoseconds per ``lookup`` of ``lookups`` texture coordinates on a ``size`` x ``size`` 8-bit
    sRGB image and a float image (REPEAT), per interpolation and access pattern: ``random`` (uniform
    coordinates: every lookup a cache miss, the bound of main memory's latency) and ``coherent`` (a
    square grid of coordinates spanning the image in row order, as the pixels of a textured surface
    seen by the camera are). The median of ``repeats`` calls after one warm-up call (which compiles
    the kernel, or loads it from numba's cache)."""
    rng = np.random.default_rng(seed)
    side = max(1, int(round(lookups ** 0.5)))
    line = (np.arange(side, dtype=np.float32) + 0.5) / side
    patterns = {"random": rng.random((lookups, 2), dtype=np.float32),
                "coherent": np.stack(np.meshgrid(line, line), axis=-1).reshape(-1, 2)}
    rows = []
    for kind, is_float in (("uint8 sRGB", False), ("float32", True)):
        pixels = rng.random(size * size * 4, dtype=np.float32)
        tex = ImageTexture.from_pixels(kind, pixels, size, size, is_float=is_float, srgb=True)
        del pixels
        for access, uv in patterns.items():
            for interpolation in TEXTURE_INTERPOLATIONS:
                lookup(tex, uv, interpolation)
                times = []
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    lookup(tex, uv, interpolation)
                    times.append(time.perf_counter() - t0)
                rows.append({"data": kind, "interpolation": interpolation, "extension": "REPEAT", "access": access,
                             "size": size, "lookups": len(uv), "ns_per_lookup": 1e9 * median(times) / len(uv),
                             "best_ns_per_lookup": 1e9 * min(times) / len(uv), "image_mb": tex.nbytes / 2 ** 20})
    return rows


def scaling_point(spec):
    """One point of the scaling part, run in a fresh process (``--scaling-point``) so that its memory is its own."""
    mem = Memory()
    baseline = mem.rss()
    kind = spec["kind"]
    if kind == "resolution":
        r = spec["resolution"]
        load(spec["scene"], r)
        rows = _methods_rows(export(), spec, {"resolution": r, "pixels": r * r}, mem)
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
        model = export()
        t_export = time.perf_counter() - t0
        t0 = time.perf_counter()
        RenderContext.build(model)
        t_ctx = time.perf_counter() - t0
        base = {"level": spec["level"], "triangles": model.triangle_count, "resolution": res, "pixels": res * res,
                "build_seconds": t_build, "export_seconds": t_export, "context_seconds": t_ctx,
                "scene_rss_before_mb": before, "scene_peak_rss_mb": mem.peak()}
        rows = _methods_rows(model, spec, base, mem)
    elif kind == "records":
        before = mem.start()
        row = query_run(records=(spec["records"],), directions=(spec["directions"],), queries=spec["queries"],
                        kinds=(spec["material"],))[0]
        row.update(rss_before_mb=before, peak_rss_mb=mem.peak())
        row["growth_mb"] = row["peak_rss_mb"] - before
        rows = [row]
    elif kind == "caustics":
        from ilv_engine.caustics import CausticCache  # noqa: PLC0415
        from ilv_engine.settings import RenderSettings  # noqa: PLC0415

        load(spec["scene"], spec["resolution"])
        ctx = RenderContext.build(export())
        before = mem.start()
        cache = CausticCache(ctx, RenderSettings())
        t0 = time.perf_counter()
        stored = cache.refine(spec["photons"])
        seconds = time.perf_counter() - t0
        rng = np.random.default_rng(0)
        pick = rng.integers(0, max(stored, 1), 100_000)
        t0 = time.perf_counter()
        cache.estimate(cache.photons.position[pick], cache.photons.normal[pick])
        est = time.perf_counter() - t0
        rows = [{"scene": spec["scene"], "photons_shot": spec["photons"], "photons_stored": int(stored),
                 "build_seconds": seconds, "cache_mb": cache.nbytes / 2 ** 20, "radius": cache.radius,
                 "estimate_us_per_point": est / len(pick) * 1e6, "rss_before_mb": before,
                 "peak_rss_mb": mem.peak(), "growth_mb": mem.peak() - before}]
    elif kind == "viewport":
        rows = [viewport_memory_row(spec, mem)]
    elif kind == "textures":
        before = mem.start()
        rows = texture_lookups(spec["size"], spec["lookups"])
        for row in rows:
            row.update(rss_before_mb=before, peak_rss_mb=mem.peak(), load_average=os.getloadavg()[0])
    else:
        raise ValueError(f"unknown scaling point {kind!r}")
    return {"rows": rows, "baseline_rss_mb": baseline, "process_peak_rss_mb": Memory.process_peak()}


def viewport_memory_row(spec, mem):
    """The viewport session's memory (issue 14): its peak RSS growth over the exported scene through an orbit
    and a still view as the viewport runs it (``viewport._session``: progressive, a frame budget), with the
    engine's code (numba, llvmlite, the kernels) loaded before; that load's own RSS is ``engine_code_mb``."""
    from .viewport import _session  # noqa: PLC0415  (viewport imports common, as this module does)

    settings = RenderSettings(**spec["rt_settings"]), ILVSettings(**spec["ilv_settings"])

    def run(model, frames, still):
        """A session on ``model`` through ``frames`` orbit frames and ``still`` still ones: its stats, the RSS
        at its end, the orbit frames it ran."""
        session = _session(model, *settings, spec["budget_ms"])
        cams = orbit_cameras(model.camera, model, spec["orbit_frames"], spec["degrees"])[:frames]
        try:
            stats = [session.step(cam).stats for cam in cams + [cams[-1]] * still]
            return stats, mem.rss(), len(cams)
        finally:
            session.close()

    # the engine's code first: numba and llvmlite imported, the compiled kernels loaded (from numba's cache, or
    # compiled) by a session of a few frames at 64 x 40. This is paid once a process, at any resolution,
    # as the viewport pays it on its first frame; it is reported apart from the session's growth.
    load(spec["scene"], (64, 40))
    model = export()
    code_before = mem.start()
    run(model, 2, 1)
    code_mb = mem.rss() - code_before
    w, h = spec["resolution"]
    load(spec["scene"], (w, h))
    model = export()
    gc.collect()
    before = mem.start()
    stats, held, frames = run(model, spec["frames"], spec["still_frames"])
    row = {"scene": spec["scene"], "resolution": [w, h], "pixels": w * h, "budget_ms": spec["budget_ms"],
           "frames": frames, "still_frames": spec["still_frames"], "records": stats[-1].get("records"),
           "ms_median": median([s["ms"] for s in stats]), "rss_before_mb": before, "peak_rss_mb": mem.peak(),
           "rss_held_mb": held, "engine_code_mb": code_mb}
    row["growth_mb"] = row["peak_rss_mb"] - before
    return row


def viewport_memory(prof, log, tmp):
    """``viewport_memory_row`` of the profile's viewport memory point in a fresh child process."""
    cfg = prof["viewport"]
    spec = dict(cfg["memory"], kind="viewport", scene=cfg["memory"].get("scene") or cfg["scenes"][0],
                orbit_frames=cfg["orbit_frames"], degrees=cfg["degrees"],
                rt_settings=prof.get("rt_settings", {}), ilv_settings=prof.get("ilv_settings", {}))
    r = _run_point(spec, tmp)
    if "error" in r:
        log(f"viewport memory: FAILED {r['error']}")
        return {"error": r["error"], "spec": spec}
    (row,) = r["rows"]
    log(f"viewport memory {row['resolution'][0]}x{row['resolution'][1]}: +{row['growth_mb']:.0f} MiB "
        f"({r['seconds']:.0f} s)")
    return dict(row, method=Memory().method + "; a fresh process; growth_mb = peak - RSS after the scene is "
                "built and exported, the engine's code loaded first (engine_code_mb: the RSS that load added, "
                "numba and the kernels, once a process)", target_growth_mb=400, seconds=r["seconds"])


def _run_point(spec, tmp, flag="--scaling-point"):
    """``scaling_point(spec)`` in a child ``python -m benchmarks.bench --scaling-point`` (or the child that
    ``flag`` names: ``--fault-run``); its result or an error."""
    fd, path = tempfile.mkstemp(suffix=".json", dir=tmp)
    os.close(fd)
    cmd = [sys.executable, "-m", "benchmarks.bench", flag, json.dumps(spec), "--result", path]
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
    """Frame time and peak memory against resolution, triangles and ILV records, a child process a point."""
    cfg = prof["scaling"]
    common = {"rt_settings": prof.get("rt_settings", {}), "ilv_settings": prof.get("ilv_settings", {}),
              "fraction": prof["orbit"]["fraction"], "next_frames": cfg["next_frames"],
              "degrees_per_frame": cfg["degrees_per_frame"]}
    out = {"memory_method": Memory().method + "; every (point, method) runs in a fresh process; growth_mb = peak - "
                                               "RSS before the measurement (after the scene is built and exported)",
           "process": "one `python -m benchmarks.bench --scaling-point` child per point and method", "errors": []}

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
    out["records"] = {"what": "benchmarks/bench_query.py: one batched ILVCache.lookup of `queries` points",
                      "queries": rc["queries"], "points": pts, "processes": procs}
    tx = cfg["textures"]
    pts, procs = collect("textures", [{"kind": "textures", "size": tx["size"], "lookups": tx["lookups"]}],
                         lambda rows: "texture lookups: " + ", ".join(
                             f"{x['data']} {x['interpolation']} {x['ns_per_lookup']:.0f} ns" for x in rows))
    out["textures"] = {"what": "textures.images.lookup of `lookups` random uv (REPEAT) on a `size` x `size` image, "
                               "ns per lookup: median of 3 calls after one warm-up call, one thread",
                       "size": tx["size"], "lookups": tx["lookups"], "target_ns_linear": 50, "points": pts,
                       "processes": procs}
    cc = cfg.get("caustics")
    if cc:
        pts, procs = collect("caustics", [{"kind": "caustics", "scene": cc["scene"], "resolution": cc["resolution"],
                                           "photons": n} for n in cc["photons"]],
                             lambda rows: f"caustics {rows[0]['photons_shot']} photons: "
                                          f"{rows[0]['build_seconds']:.2f} s, {rows[0]['cache_mb']:.0f} MB, "
                                          f"+{rows[0]['growth_mb']:.0f} MiB")
        out["caustics"] = {"what": "CausticCache.refine(photons) on the scene (one pass: shooting, the grid, the "
                                   "later vertices' table), then CausticCache.estimate at 100,000 stored photons' "
                                   "places (points in the caustics: the dense case)", "scene": cc["scene"],
                           "points": pts, "processes": procs}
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
