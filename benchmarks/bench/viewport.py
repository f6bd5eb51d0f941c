"""The viewport part (issue 14): this engine's viewport against Cycles' viewport at the same frame time.

``python -m benchmarks.bench --parts viewport [--quick] [--scenes ...] [--budget-ms 33 100 250]
[--still-s 10] [--reference-samples 1024]`` (not a default part). Per scene and resolution:

* an orbit (``camera.orbit_cameras``: 20 degrees in 40 frames; ``--quick`` runs its first 12 frames, same
  speed) through ``ViewportSession`` as the viewport makes it (``budget_ms``, ``progressive``,
  ``records_per_frame`` = ``blender.viewport.VIEWPORT_RECORDS_PER_FRAME``), once per frame budget;
* Cycles at the same budget as its viewport does it: the resolution divider (1, 2, 4 ...) whose 1-sample
  render fits the budget, upscaled bilinearly to full size, with and without OpenImageDenoise (the
  denoised frames only where the denoised render fits the budget; else its time and ``fits: false``).
  A ``bpy.ops.render.render`` call has a fixed cost (scene sync, the EXR written and read) that Cycles'
  viewport does not pay on every frame: it is measured (a 1-sample 4 x 4 px render) and taken off each
  call's time before the divider is chosen (``render_seconds``), the choice kinder to Cycles;
* per reference frame (every ``reference_every``-th and the last): relMSE (eps 0.01) and HDR-FLIP against
  a cached Cycles reference of that view (``common.view_reference``), and every frame's time;
* after the camera stops, error against wall time over ``still_s``: the session refining the last view,
  and the same with ``denoise.denoise_view`` (part A's OpenImageDenoise with first-hit albedo / normal)
  applied as the viewport does (after ``worker.DENOISE_START_FRAMES`` still frames, then at most once a
  second; its cost counted on the same clock), against Cycles' progressive render (1, 2, 4 ... samples,
  each a whole timed render, +- OIDN): the time to relMSE 0.01 and 0.003 of each.

The viewport session's memory (RSS growth over the exported scene, 1280 x 800) is a ``scaling`` child
process (``scaling.viewport_memory``).
"""
from __future__ import annotations

import contextlib
import time

import numpy as np

from ilv_engine.blender.scenes import scene_name
from ilv_engine.camera import orbit_cameras
from ilv_engine.ilv import ILVSettings
from ilv_engine.session import ViewportSession
from ilv_engine.settings import RenderSettings

from .common import cycles, errors, export, load, mean, median, reference_frames, set_camera, view_reference

DIVIDERS = (1, 2, 4, 8, 16, 32, 64)  # Cycles' viewport resolution dividers (powers of two)
MIN_SIDE = 8          # the smallest image side a divider may leave
THRESHOLDS = (0.01, 0.003)  # the relMSE targets after the camera stops
FIXED_SIZE = (4, 4)   # the render whose time is a bpy render call's fixed cost
DENOISE_EVERY_S = 1.0  # the viewport denoises a refining view at most once a second (Cycles' scheduler)


def _denoise_api():
    """(the ``ilv_engine.denoise`` module, its process-wide Denoiser, None) when OpenImageDenoise can run,
    else (None, None, why not): part A's module is imported lazily (it may be missing)."""
    try:
        from ilv_engine import denoise  # noqa: PLC0415
    except ImportError as exc:
        return None, None, f"ilv_engine.denoise cannot be imported: {exc}"
    denoiser = denoise.get_denoiser()
    if not denoiser.available:
        return None, None, denoiser.message or "OpenImageDenoise is not available"
    return denoise, denoiser, None


def _denoise_start_frames():
    """The still frames after which the viewport denoises (``worker.DENOISE_START_FRAMES``; 1 before it exists)."""
    from ilv_engine import worker  # noqa: PLC0415

    return int(getattr(worker, "DENOISE_START_FRAMES", 1))


def _records_per_frame():
    from ilv_engine.blender.viewport import VIEWPORT_RECORDS_PER_FRAME  # noqa: PLC0415

    return VIEWPORT_RECORDS_PER_FRAME


@contextlib.contextmanager
def sized(scene, width, height):
    """The bpy scene rendered at ``width`` x ``height`` (100 %) inside the block, its size restored after."""
    r = scene.render
    saved = (r.resolution_x, r.resolution_y, r.resolution_percentage)
    r.resolution_x, r.resolution_y, r.resolution_percentage = int(width), int(height), 100
    try:
        yield
    finally:
        r.resolution_x, r.resolution_y, r.resolution_percentage = saved


def upscale(image, width, height):
    """Bilinear upscaling of ``image`` (h, w, 3) to (height, width, 3), pixel centres aligned, edges clamped
    (a texture drawn with linear filtering, as a viewport draws a divided render)."""
    img = np.asarray(image, np.float32)
    h0, w0 = img.shape[:2]
    if (h0, w0) == (height, width):
        return img

    def axis(n_out, n_in):
        x = np.clip((np.arange(n_out) + 0.5) * n_in / n_out - 0.5, 0.0, n_in - 1)
        i0 = np.floor(x).astype(np.intp)
        return i0, np.minimum(i0 + 1, n_in - 1), (x - i0).astype(np.float32)

    y0, y1, fy = axis(height, h0)
    x0, x1, fx = axis(width, w0)
    fx = fx[None, :, None]
    rows0, rows1 = img[y0], img[y1]
    top = rows0[:, x0] * (1 - fx) + rows0[:, x1] * fx
    bottom = rows1[:, x0] * (1 - fx) + rows1[:, x1] * fx
    return top * (1 - fy[:, None, None]) + bottom * fy[:, None, None]


def divider_sizes(width, height):
    """(divider, (w, h)) of every divider that leaves at least MIN_SIDE pixels a side (1 always)."""
    out = []
    for d in DIVIDERS:
        size = (max(1, round(width / d)), max(1, round(height / d)))
        if d > 1 and min(size) < MIN_SIDE:
            break
        out.append((d, size))
    return out


def cycles_timing(scene, tmp, width, height, repeats, oidn, budgets_ms):
    """The best of ``repeats`` 1-sample Cycles calls at each divider (+ OIDN where available) and the fixed cost
    of a call (the same at FIXED_SIZE). Dividers from 1 up, until both fit the smallest budget (a larger one is
    never chosen then); the denoised call only where the plain one fits the largest budget (it costs more)."""
    def timed(denoise):  # the best call: the least disturbed by whatever else runs on the machine
        return min(cycles(scene, tmp, 1, denoise, seed=1)[1] for _ in range(repeats))

    with sized(scene, *FIXED_SIZE):
        cycles(scene, tmp, 1, False, seed=1)  # the first call of a scene syncs it: not timed
        fixed = {"seconds": timed(False)}
        if oidn:
            fixed["oidn_seconds"] = timed(True)
    rows = []
    for d, (w, h) in divider_sizes(width, height):
        with sized(scene, w, h):
            row = {"divider": d, "size": [w, h], "seconds": timed(False)}
            row["render_seconds"] = max(row["seconds"] - fixed["seconds"], 0.0)
            if oidn and 1000.0 * row["render_seconds"] <= max(budgets_ms):
                row["oidn_seconds"] = timed(True)
                row["oidn_render_seconds"] = max(row["oidn_seconds"] - fixed["oidn_seconds"], 0.0)
        rows.append(row)
        if all(1000.0 * row.get(k, np.inf) <= min(budgets_ms)
               for k in ("render_seconds",) + (("oidn_render_seconds",) if oidn else ())):
            break
    return {"fixed_seconds": fixed["seconds"], "fixed_oidn_seconds": fixed.get("oidn_seconds"),
            "fixed_size": list(FIXED_SIZE), "repeats": repeats, "dividers": rows,
            "how": "the best of `repeats` whole bpy.ops.render.render calls (1 sample, seed 1) per divider; "
                   "render_seconds = seconds - fixed_seconds, the call's fixed cost (the same render at 4 x 4 px); "
                   "with OIDN less fixed_oidn_seconds (the denoiser's set-up too: Cycles' viewport keeps its denoiser "
                   "from frame to frame)"}


def choose_divider(timing, budget_ms, denoise):
    """Cycles' configuration at ``budget_ms``: the smallest divider whose render (less the call's fixed cost)
    fits the budget; none fitting: the largest divider, ``fits`` False."""
    key = "oidn_render_seconds" if denoise else "render_seconds"
    rows = [r for r in timing["dividers"] if key in r] or timing["dividers"][-1:]
    fit = [r for r in rows if r.get(key, np.inf) * 1000.0 <= budget_ms]
    row = fit[0] if fit else rows[-1]
    untimed = key not in row  # the denoised call was not timed: the plain one fits no budget at any divider
    return {"divider": row["divider"], "size": row["size"], "fits": bool(fit), "denoise": denoise,
            "render_ms": None if untimed else 1000.0 * row[key],
            "call_ms": None if untimed else 1000.0 * row[key.replace("render_", "")]}


def _cycles_orbit(scene, cams, tmp, config, refs, width, height):
    """Cycles 1 spp at ``config``'s divider on every frame (seed = frame + 1), upscaled, errors at ``refs``."""
    pts = []
    with sized(scene, *config["size"]):
        for k, cam in enumerate(cams):
            set_camera(scene, cam)
            img, sec = cycles(scene, tmp, 1, config["denoise"], seed=k + 1)
            p = {"frame": k, "ms": 1000.0 * sec}
            if k in refs:
                p.update(errors(upscale(img, width, height), refs[k]))
            pts.append(p)
    return pts


def _session(model, st, ilv, budget_ms):
    """A viewport session as the viewport makes it (``blender/viewport.py``)."""
    return ViewportSession(model, st, "ilv", ilv, budget_ms=budget_ms, seed=0, progressive=True,
                           records_per_frame=_records_per_frame())


def _ilv_orbit(session, cams, ref_frames):
    """Step ``session`` through ``cams``: per-frame points and copies of the reference frames' images
    (their errors are computed after the orbit: the records thread works between frames)."""
    pts, shots = [], {}
    for k, cam in enumerate(cams):
        r = session.step(cam)
        pts.append({"frame": k, "ms": r.stats["ms"], "pixels": r.stats["pixels"], "records": r.stats.get("records")})
        if k in ref_frames:
            shots[k] = np.array(r.image, np.float32, copy=True)
    return pts, shots


def _marks(still_s):
    """The still clock's evaluation times: 2^(1/3) apart from 50 ms to ``still_s``."""
    marks, t = [], 0.05
    while t < still_s:
        marks.append(t)
        t *= 2 ** (1 / 3)
    return marks


def _ilv_still(session, camera, still_s, denoise_api):
    """The session refining ``camera`` (the view the orbit stopped at) for ``still_s`` seconds of its own
    clock, denoised as the viewport does it. Returns (undenoised shots, denoised shots, steps, messages):
    shots are (seconds, step, image); the clock counts the steps' and the denoiser's time only."""
    denoise, denoiser, _ = denoise_api
    start = _denoise_start_frames()
    marks = _marks(still_s)
    shots, den_shots, messages = [], [], []
    clock, steps, last_denoise, aux = 0.0, 0, None, None
    while clock < still_s:
        t0 = time.perf_counter()
        r = session.step(camera)
        clock += time.perf_counter() - t0
        step_clock = clock
        steps += 1
        if (marks and clock >= marks[0]) or clock >= still_s:
            shots.append((clock, steps, np.array(r.image, np.float32, copy=True)))
            marks = [m for m in marks if m > clock]
        if denoise is not None and steps >= start and (last_denoise is None or clock - last_denoise >= DENOISE_EVERY_S):
            last_denoise = clock
            t0 = time.perf_counter()
            try:
                image, aux = denoise.denoise_view(session.ctx, camera, r.image, denoiser, aux)
            except Exception as exc:  # noqa: BLE001  (a failing denoise: recorded, the run goes on)
                messages.append(f"denoise failed at step {steps}: {type(exc).__name__}: {exc}")
                denoise = None
                continue
            clock += time.perf_counter() - t0
            den_shots.append((clock, steps, np.array(image, np.float32, copy=True)))
    if not shots or shots[-1][1] != steps:  # the denoiser's time ended the clock: the last step's image too
        shots.append((step_clock, steps, np.array(r.image, np.float32, copy=True)))
    return shots, den_shots, steps, messages


def _cycles_still(scene, camera, tmp, still_s, max_samples, ref, denoise):
    """Cycles' progressive render of ``camera``: 1, 2, 4 ... samples, each a whole timed render (seed 1), until
    a render takes ``still_s`` or the samples reach ``max_samples``."""
    set_camera(scene, camera)
    pts, s = [], 1
    while s <= max_samples:
        img, sec = cycles(scene, tmp, s, denoise, seed=1)
        pts.append({"samples": s, "seconds": sec, **errors(img, ref)})
        if sec >= still_s:
            break
        s *= 2
    return pts


def time_to(pts, threshold):
    """The first ``seconds`` of a curve whose relMSE is at or below ``threshold`` (None: never)."""
    return next((p["seconds"] for p in pts if p["relmse"] <= threshold), None)


def _curve_figures(pts, ref_frames):
    """Mean relMSE / HDR-FLIP over the reference frames, the last frame's, the median frame time of all."""
    at = [pts[k] for k in ref_frames]
    return {"relmse_mean": mean([p.get("relmse") for p in at]), "flip_mean": mean([p.get("flip") for p in at]),
            "relmse_last": at[-1].get("relmse"), "flip_last": at[-1].get("flip"),
            "ms_median": median([p["ms"] for p in pts])}


def _ratio(a, b):
    return None if a is None or b is None or b <= 0 else a / b


def _budget_run(ctx, budget_ms, cycles_runs):
    """The figures of one frame budget: the ILV orbit and still view, Cycles' two configurations (frames
    memoised in ``cycles_runs`` by divider and denoise: budgets that choose the same render share them) at
    the budget and, where the ILV's frames took longer (its median after the first), at that time
    (``at_ilv_ms``)."""
    (scene, model, cams, refs, ref_frames, tmp, st, ilv, timing, oidn, still_s, denoise_api, log,
     label, ref_still) = ctx
    session = _session(model, st, ilv, budget_ms)
    try:
        pts, shots = _ilv_orbit(session, cams, set(ref_frames))
        shots_still, den_still, steps, messages = _ilv_still(session, cams[-1], still_s, denoise_api)
    finally:
        session.close()
    for k, img in shots.items():
        pts[k].update(errors(img, refs[k]))
    ilv = {"frames": pts, **_curve_figures(pts, ref_frames), "ms_median_next": median([p["ms"] for p in pts[1:]]),
           "records": pts[-1]["records"]}
    out = {"budget_ms": budget_ms, "ilv": ilv}
    out.update(_cycles_at(ctx, budget_ms, ilv, cycles_runs))
    # the same at the ILV's own frame time where its frames overran the budget: Cycles given as long a frame
    spent = ilv["ms_median_next"]
    if spent is not None and spent > budget_ms:
        out["at_ilv_ms"] = {"budget_ms": spent, **_cycles_at(ctx, spent, ilv, cycles_runs)}
    still = {"steps": steps, "messages": messages,
             "ilv": [{"seconds": t, "step": k, **errors(img, ref_still)} for t, k, img in shots_still],
             "ilv_oidn": [{"seconds": t, "step": k, **errors(img, ref_still)} for t, k, img in den_still]}
    if denoise_api[0] is None:
        still["denoise_note"] = denoise_api[2]
    still["time_to"] = {m: {str(thr): time_to(still[m], thr) for thr in THRESHOLDS} for m in ("ilv", "ilv_oidn")}
    out["still"] = still
    log(f"{label} {budget_ms} ms: ilv median {ilv['ms_median']:.0f} ms relMSE {ilv['relmse_mean']:.4f}"
        + "".join(f", {k} /{out[k]['divider']} relMSE {out[k]['relmse_mean']:.4f}" for k in ("cycles", "cycles_oidn")
                  if out.get(k, {}).get("frames"))
        + f"; still {steps} steps, {len(den_still)} denoised, to 0.01: {still['time_to']['ilv']['0.01']}")
    return out


def _cycles_at(ctx, budget_ms, ilv, cycles_runs):
    """Cycles' two configurations at ``budget_ms`` (frames memoised in ``cycles_runs`` by divider and
    denoise), the better one that fits and the ILV's ratios to it."""
    (scene, _model, cams, refs, ref_frames, tmp, _st, _ilv, timing, oidn, *_rest) = ctx
    w, h = cams[0].width, cams[0].height
    out = {}
    for key, denoise in (("cycles", False), ("cycles_oidn", True)):
        if denoise and not oidn:
            continue
        config = choose_divider(timing, budget_ms, denoise)
        if denoise and not config["fits"]:
            out[key] = dict(config, frames=[], note="the denoised 1-sample render does not fit the budget at any "
                                                    "divider: not run")
            continue
        memo = (config["divider"], denoise)
        if memo not in cycles_runs:
            cycles_runs[memo] = _cycles_orbit(scene, cams, tmp, config, refs, w, h)
        cpts = cycles_runs[memo]
        out[key] = dict(config, frames=cpts, **_curve_figures(cpts, ref_frames))
    run = [k for k in ("cycles", "cycles_oidn") if out.get(k, {}).get("frames")]
    fitting = [k for k in run if out[k]["fits"]] or run
    best = min(fitting, key=lambda k: out[k]["relmse_mean"]) if fitting else None
    out["cycles_best"] = best
    if best:
        out["ratios"] = {"relmse_mean": _ratio(ilv["relmse_mean"], out[best]["relmse_mean"]),
                         "flip_mean": _ratio(ilv["flip_mean"], out[best]["flip_mean"])}
    return out


def bench_viewport_scene(spec, prof, log, tmp, oidn):
    """Every resolution and budget of one scene (see the module docstring)."""
    cfg = prof["viewport"]
    name = scene_name(spec)
    st = RenderSettings(**prof.get("rt_settings", {}))
    ilv = ILVSettings(**prof.get("ilv_settings", {}))
    denoise_api = _denoise_api()
    runs = {}
    for w, h in cfg["resolutions"]:
        label = f"{name} viewport {w}x{h}"
        t0 = time.perf_counter()
        scene = load(spec, (w, h))
        model = export()
        cams = orbit_cameras(model.camera, model, cfg["orbit_frames"], cfg["degrees"])[:cfg["frames"]]
        ref_frames = reference_frames(len(cams), cfg["reference_every"])
        refs, metas = {}, []
        for k in ref_frames:
            refs[k], meta = view_reference(spec, scene, cams[k], cfg["reference_samples"], tmp)
            metas.append({"frame": k, **meta})
        log(f"{label}: references at frames {ref_frames} ({cfg['reference_samples']} spp, "
            f"{sum(not m['cached'] for m in metas)} rendered)")
        timing = cycles_timing(scene, tmp, w, h, cfg["timing_repeats"], oidn, cfg["budgets_ms"])
        log(f"{label}: Cycles 1 spp call {timing['fixed_seconds'] * 1000:.0f} ms fixed; " + ", ".join(
            f"/{r['divider']} {r['render_seconds'] * 1000:.0f} ms" for r in timing["dividers"]))
        still_samples = cfg.get("still_reference_samples") or cfg["reference_samples"]
        if still_samples == cfg["reference_samples"]:
            ref_still, still_meta = refs[len(cams) - 1], metas[-1]
        else:
            ref_still, meta = view_reference(spec, scene, cams[-1], still_samples, tmp)
            still_meta = {"frame": len(cams) - 1, **meta}
            log(f"{label}: the stopped view's reference {still_samples} spp ({'cached' if meta['cached'] else 'rendered'})")
        ctx = (scene, model, cams, refs, ref_frames, tmp, st, ilv, timing, oidn, cfg["still_s"], denoise_api, log,
               label, ref_still)
        cycles_runs = {}
        budgets = {f"{b:g}": _budget_run(ctx, b, cycles_runs) for b in cfg["budgets_ms"]}
        cstill = {"cycles": _cycles_still(scene, cams[-1], tmp, cfg["still_s"], still_samples // 2, ref_still, False)}
        if oidn:
            cstill["cycles_oidn"] = _cycles_still(scene, cams[-1], tmp, cfg["still_s"], still_samples // 2, ref_still,
                                                  True)
        cstill["time_to"] = {m: {str(thr): time_to(cstill[m], thr) for thr in THRESHOLDS}
                             for m in ("cycles", "cycles_oidn") if m in cstill}
        for b in budgets.values():  # the target: ILV's time to 0.003 over Cycles + OIDN's
            ours = [t for t in (b["still"]["time_to"][m]["0.003"] for m in ("ilv", "ilv_oidn")) if t is not None]
            theirs = cstill["time_to"].get("cycles_oidn", cstill["time_to"]["cycles"])["0.003"]
            b["still"]["time_to_0.003_over_cycles_oidn"] = _ratio(min(ours) if ours else None, theirs)
        runs[f"{w}x{h}"] = {
            "resolution": [w, h], "frames": len(cams), "degrees": cfg["degrees"] * (len(cams) - 1) /
            max(cfg["orbit_frames"] - 1, 1), "orbit": f"{cfg['degrees']} degrees in {cfg['orbit_frames']} frames"
            + ("" if len(cams) == cfg["orbit_frames"] else f", its first {len(cams)} frames"),
            "reference": {"renderer": "cycles", "samples": cfg["reference_samples"], "seed": 0,
                          "every": cfg["reference_every"], "frames": ref_frames, "views": metas,
                          "still": still_meta},
            "cycles_timing": timing, "budgets": budgets, "still_cycles": cstill,
            "seconds": time.perf_counter() - t0}
    return {"spec": spec, "triangles": model.triangle_count, "render_settings": st.as_dict(),
            "records_per_frame": _records_per_frame(), "denoise_start_frames": _denoise_start_frames(),
            "denoiser": {"available": denoise_api[0] is not None, "message": denoise_api[2]}, "runs": runs}


def warm_up(log):
    """Load (or compile) the kernels the part times on a 16 px Cornell Box 1: the session's, the denoiser's."""
    t0 = time.perf_counter()
    load("cornell_box_1", 16)
    model = export()
    cams = orbit_cameras(model.camera, model, 3, 2.0)
    session = _session(model, RenderSettings(), ILVSettings(), 100)
    try:
        for cam in cams + [cams[-1], cams[-1]]:
            image = session.step(cam).image
        denoise, denoiser, _ = _denoise_api()
        if denoise is not None:
            denoise.denoise_view(session.ctx, cams[-1], image, denoiser)
    finally:
        session.close()
    log(f"viewport warm-up: {time.perf_counter() - t0:.1f} s")


def bench_viewport(prof, log, tmp, oidn, scenes, save):
    """Every scene of the profile's viewport part into ``scenes`` (name -> figures); ``save()`` after each."""
    warm_up(log)
    for spec in prof["viewport"]["scenes"]:
        scenes[scene_name(spec)] = bench_viewport_scene(spec, prof, log, tmp, bool(oidn.get("available")))
        save()
    return scenes
