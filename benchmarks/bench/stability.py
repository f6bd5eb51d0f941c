"""The stability part (issue 16): per stress case, every method's error and flicker where it fails,
and each mitigation toggled against the defaults.

``python -m benchmarks.bench --parts stability [--scenes ...] [--quick]`` (not a default part). Per case
(``sample_scenes.stress``; ``--scenes`` takes any sample name, a ``.blend`` or a builder ``.py``):

* ``f12``: whole images through ``methods.render``: rt and ilv at the render settings' defaults, rt at
  the ilv's time (its pixel samples scaled by t_ilv / t_rt), Cycles at the ilv's time (its samples from a
  1- and a 4-sample timing) with and without OpenImageDenoise; each against one cached Cycles reference:
  seconds, relMSE, HDR-FLIP, the mean relMSE of the worst 1 % of pixels (``metrics.worst_error``), the
  share of the luminance error's energy its 3-pixel blur keeps (``metrics.blotch_share``: a blotch ~1,
  noise ~0.01; the issue's target <= 0.5), the ILV records.
* ``orbit``: the case's camera motion (``camera_path``), then ``hold_frames`` frames of its last view
  (a still view: the render cache refines, old records are refreshed), through ``ViewportSession`` for
  rt, rc and ilv, beside Cycles at 1 sample a frame (+ OIDN) over the motion; a Cycles reference of every
  frame's view: per frame ms, relMSE, HDR-FLIP; over the motion the temporal flicker
  (``flicker.temporal_flicker`` with the references: its ``ratio`` is the issue's figure, target
  <= 1.5) and over the held frames the last frame's error and the flicker of the still view.
* ``mitigations``: each of :data:`MITIGATIONS` toggled against the defaults (on where the default is
  off, off where it is on): the ilv F12 (the mitigations of the ILV records only) and the ilv orbit.
"""
from __future__ import annotations

import time

import numpy as np

from ilv_engine import flicker, metrics
from ilv_engine.blender import reference
from ilv_engine.blender.scenes import load_scene, scene_name
from ilv_engine.camera import camera_path
from ilv_engine.ilv import ILVSettings
from ilv_engine.integrator import RenderContext
from ilv_engine.methods import render
from ilv_engine.session import ViewportSession
from ilv_engine.settings import RenderSettings
from sample_scenes import stress

from .common import cycles, errors, export, load, mean, median, set_camera, view_reference

# name -> (settings it lives in: "ilv" ILVSettings / "render" RenderSettings, values "on", values "off",
# whether an F12 shows it (the ILV records' own mitigations; the others act in the viewport only))
MITIGATIONS = {
    "neighbour_clamping": ("ilv", {"neighbour_clamping": True}, {"neighbour_clamping": False}, True),
    "clamp_extrapolation": ("ilv", {"clamp_extrapolation": True}, {"clamp_extrapolation": False}, True),
    "leak_guard": ("ilv", {"leak_guard": True}, {"leak_guard": False}, True),
    "screen_spacing": ("ilv", {"min_radius_pixels": 4.0, "max_radius_pixels": 96.0},
                       {"min_radius_pixels": 0.0, "max_radius_pixels": 1e9}, True),
    "refresh": ("ilv", {"refresh_age": 4}, {"refresh_age": 0}, False),
    "priority_edges": ("render", {"priority_edges": 0.5}, {"priority_edges": 0.0}, False),
    "priority_change": ("render", {"priority_change": 1.0}, {"priority_change": 0.0}, False),
}


def toggled(name):
    """(state, render overrides, ILV overrides) of mitigation ``name`` toggled against the defaults:
    state "on" where the default is off (every field at its "off" value), else "off"."""
    where, on, off, _ = MITIGATIONS[name]
    defaults = (ILVSettings() if where == "ilv" else RenderSettings())
    is_off = all(getattr(defaults, k) == v for k, v in off.items())
    state, values = ("on", dict(on)) if is_off else ("off", dict(off))
    return state, (values if where == "render" else {}), (values if where == "ilv" else {})


def image_figures(image, ref):
    """relMSE, mean ratio, HDR-FLIP, worst 1 % relMSE and blotch share of one image against its reference."""
    image = np.asarray(image, np.float32)
    out = errors(image, ref)
    out["worst_1pct"] = metrics.worst_error(image, ref, share=0.01)
    out["blotch"] = metrics.blotch_share(image, ref, radius=3.0)
    return out


def _settings(prof, rt=None, ilv=None):
    """Render and ILV settings: the defaults with the profile's overrides (the tiny mode's) and ``rt`` / ``ilv``."""
    return (RenderSettings(**{**prof.get("rt_settings", {}), **(rt or {})}),
            ILVSettings(**{**prof.get("ilv_settings", {}), **(ilv or {})}))


# --------------------------------------------------------------------------- F12

def _render(model, st, method, ilv, ref):
    ctx = RenderContext.build(model)
    t0 = time.perf_counter()
    result, _ = render(ctx, model.camera, st, method, ilv_settings=ilv)
    seconds = time.perf_counter() - t0
    point = {"seconds": seconds, "pixel_samples": st.pixel_samples, **image_figures(result.combined, ref)}
    for k in ("records", "records_created"):
        if k in result.stats:
            point[k] = int(result.stats[k])
    return point


def _rt_equal_time(model, st, t_rt, seconds, ref):
    """The RT at about ``seconds``: its pixel samples and gather cells (M x N, shared by a pixel's samples:
    the pixel samples alone barely change its time) scaled by seconds / its time, once more from the
    measured time when that is more than 30 % off."""
    p = None
    for _ in range(2):
        r = seconds / max(t_rt, 1e-9)
        st = st.with_(pixel_samples=max(1, round(st.pixel_samples * r)), gather_m=max(1, round(st.gather_m * r ** 0.5)),
                      gather_n=max(1, round(st.gather_n * r ** 0.5)))
        p = _render(model, st, "rt", None, ref)
        p["gather"] = [st.gather_m, st.gather_n]
        t_rt = p["seconds"]
        if abs(t_rt / seconds - 1.0) <= 0.3:
            break
    return p


def _cycles_samples(t1, t4, seconds, cap):
    """Samples whose Cycles call takes about ``seconds``: t(s) = a + b s fitted to the 1- and 4-sample calls."""
    b = max((t4 - t1) / 3.0, 1e-6)
    a = t1 - b
    return int(np.clip(round((seconds - a) / b), 1, cap))


def bench_f12(spec, cfg, prof, log, tmp, oidn):
    """The F12 figures of one case (methods at defaults and at equal time) and of its F12 mitigations."""
    name = scene_name(spec)
    res, spp = cfg["f12_resolution"], cfg["f12_reference_samples"]
    key = reference.reference_key(spec, res, res, spp)
    ref, ref_stats = reference.cached_reference(spec, (res, res), spp, load_scene)
    cached = ref_stats["cached"]
    scene = load(spec, res)
    model = export()
    st, ilv = _settings(prof)
    methods = {"rt": _render(model, st, "rt", None, ref), "ilv": _render(model, st, "ilv", ilv, ref)}
    t_ilv = methods["ilv"]["seconds"]
    methods["rt_equal_time"] = _rt_equal_time(model, st, methods["rt"]["seconds"], t_ilv, ref)
    seed = cfg.get("cycles_seed", 1)  # not the reference's seed
    _, t1 = cycles(scene, tmp, 1, False, seed)
    _, t4 = cycles(scene, tmp, 4, False, seed)
    samples = _cycles_samples(t1, t4, t_ilv, spp)
    for label, denoise in (("cycles_equal_time", False), ("cycles_equal_time_oidn", True)):
        if denoise and not oidn.get("available"):
            continue
        img, sec = cycles(scene, tmp, samples, denoise, seed)
        methods[label] = {"seconds": sec, "samples": samples, **image_figures(img, ref)}
    log(f"{name} f12: " + ", ".join(f"{m} {p['seconds']:.2f} s FLIP {p['flip'] or 0:.3f} blotch {p['blotch']:.2f}"
                                    for m, p in methods.items()))
    mitigations = {}
    for m in cfg["mitigations"]:
        if not MITIGATIONS[m][3]:
            continue
        state, rt_over, ilv_over = toggled(m)
        st_m, ilv_m = _settings(prof, rt_over, ilv_over)
        mitigations[m] = _render(model, st_m, "ilv", ilv_m, ref)
        log(f"{name} f12 ilv {m} {state}: {mitigations[m]['seconds']:.2f} s FLIP {mitigations[m]['flip'] or 0:.3f}")
    return {"resolution": [res, res], "triangles": model.triangle_count,
            "reference": {"renderer": "cycles", "samples": spp, "seed": 0, "seconds": ref_stats.get("seconds"),
                          "cached": cached, "key": key},
            "render_settings": st.as_dict(), "cycles_seed": seed, "cycles_timing": {"1": t1, "4": t4},
            "methods": methods}, mitigations


# --------------------------------------------------------------------------- orbit

def _session_frames(model, cams, method, st, ilv, fraction):
    """Step a ViewportSession through ``cams``: (images, per-frame points)."""
    session = ViewportSession(model, st, method, ilv, fraction=fraction, seed=0)
    images, pts = [], []
    try:
        for k, cam in enumerate(cams):
            r = session.step(cam)
            images.append(np.array(r.image, np.float32, copy=True))
            p = {"frame": k, "ms": r.stats["ms"], "pixels": r.stats["pixels"]}
            if "records" in r.stats:
                p.update(records=r.stats["records"], records_created=r.stats["records_created"])
            pts.append(p)
    finally:
        session.close()
    return images, pts


def _cycles_frames(scene, cams, tmp, denoise):
    images, pts = [], []
    for k, cam in enumerate(cams):
        set_camera(scene, cam)
        img, sec = cycles(scene, tmp, 1, denoise, seed=k + 1)
        images.append(img)
        pts.append({"frame": k, "ms": 1000 * sec, "pixels": cam.width * cam.height})
    return images, pts


def _orbit_figures(images, pts, refs, cams, motion_frames, tracer):
    """Per-frame errors into ``pts``; the run's means, its flicker over the motion and over the held frames."""
    for p, img, ref in zip(pts, images, refs):
        p.update(errors(img, ref))
    n = motion_frames
    fl = flicker.temporal_flicker(images[:n], cams[:n], tracer, references=refs[:n])
    out = {"frames": pts, "ms_first": pts[0]["ms"], "ms_median_next": median([p["ms"] for p in pts[1:n]]),
           "relmse_mean": mean([p["relmse"] for p in pts[:n]]), "flip_mean": mean([p.get("flip") for p in pts[:n]]),
           "flicker": fl["flicker"], "flicker_ratio": fl["ratio"], "reference_flicker": fl["reference_flicker"],
           "mask_share": fl["mask_share"], "per_pair_flicker": fl["per_pair"]}
    if "records" in pts[-1]:
        out["records"] = int(pts[-1]["records"])
    if len(images) > n:  # the held view: its last frame's error and how much the still image changed
        held = images[n - 1:]
        hf = flicker.temporal_flicker(held, cams[n - 1:], tracer)
        out["hold"] = {"frames": len(images) - n, "relmse_last": pts[-1]["relmse"], "flip_last": pts[-1].get("flip"),
                       "flicker": hf["flicker"]}
    return out


def bench_orbit(spec, cfg, prof, log, tmp, oidn):
    """The orbit figures of one case (rt, rc, ilv, Cycles 1 spp +- OIDN) and of its ilv mitigations."""
    name = scene_name(spec)
    res = cfg["orbit_resolution"]
    scene = load(spec, res)
    model = export()
    motion = stress.motion_of(name)
    path = camera_path(model.camera, model, motion)
    if cfg.get("frames"):
        path = path[:max(2, int(cfg["frames"]))]  # the case's motion, cut short (same speed)
    n, hold = len(path), int(cfg.get("hold_frames", 0))
    cams = path + [path[-1]] * hold  # the same Camera object: the session sees a still view
    refs, metas = [], []
    for cam in path:
        img, meta = view_reference(spec, scene, cam, cfg["orbit_reference_samples"], tmp)
        refs.append(img)
        metas.append(meta)
    refs += [refs[-1]] * hold
    log(f"{name} orbit: {n} frames + {hold} held, references {cfg['orbit_reference_samples']} spp "
        f"({sum(not m['cached'] for m in metas)} rendered)")
    tracer = RenderContext.build(model).tracer
    st, ilv = _settings(prof)
    methods = {}
    for method in ("rt", "rc", "ilv"):
        images, pts = _session_frames(model, cams, method, st, ilv, cfg["fraction"])
        methods[method] = _orbit_figures(images, pts, refs, cams, n, tracer)
    for label, denoise in (("cycles_1spp", False), ("cycles_1spp_oidn", True)):
        if denoise and not oidn.get("available"):
            continue
        images, pts = _cycles_frames(scene, path, tmp, denoise)
        methods[label] = _orbit_figures(images, pts, refs[:n], path, n, tracer)
    log(f"{name} orbit: " + ", ".join(f"{m} relMSE {v['relmse_mean']:.4f} flicker x{_x(v['flicker_ratio'])}"
                                      for m, v in methods.items()))
    mitigations = {}
    for m in cfg["mitigations"]:
        state, rt_over, ilv_over = toggled(m)
        st_m, ilv_m = _settings(prof, rt_over, ilv_over)
        images, pts = _session_frames(model, cams, "ilv", st_m, ilv_m, cfg["fraction"])
        mitigations[m] = _orbit_figures(images, pts, refs, cams, n, tracer)
        log(f"{name} orbit ilv {m} {state}: relMSE {mitigations[m]['relmse_mean']:.4f} flicker "
            f"x{_x(mitigations[m]['flicker_ratio'])}")
    return {"resolution": [res, res], "motion": motion, "frames": n, "hold_frames": hold, "fraction": cfg["fraction"],
            "render_settings": st.as_dict(),
            "reference": {"renderer": "cycles", "samples": cfg["orbit_reference_samples"], "seed": 0,
                          "views": metas, "flicker": methods["ilv"]["reference_flicker"]},
            "cycles_note": "a fresh 1-sample render of each frame's view (seed = frame + 1), whole operator call",
            "methods": methods}, mitigations


def _x(v):
    return "-" if v is None else f"{v:.2f}"


# --------------------------------------------------------------------------- the part

def _warm_up(cfg, log):
    """Load (or compile) every kernel the part times, each mitigation's included, on a 16 px Cornell
    Box 1, so that the first case's seconds (and the equal-time budgets taken from them) are not the JIT's."""
    t0 = time.perf_counter()
    load("cornell_box_1", 16)
    model = export()
    cams = camera_path(model.camera, model, {"kind": "orbit", "degrees": 5.0, "frames": 2})
    cams.append(cams[-1])
    variants = [({}, {})] + [toggled(m)[1:] for m in cfg["mitigations"]]
    for rt_over, ilv_over in variants:
        st, ilv = _settings({"rt_settings": {"pixel_samples": 1, "gather_m": 4, "gather_n": 8}}, rt_over, ilv_over)
        ctx = RenderContext.build(model)
        render(ctx, model.camera, st, "ilv", ilv_settings=ilv)
        for method in ("rc", "ilv"):
            _session_frames(model, cams, method, st, ilv, 0.5)
    render(RenderContext.build(model), model.camera, st, "rt")
    log(f"stability warm-up (the kernels of every method and mitigation): {time.perf_counter() - t0:.1f} s")


def bench_stability(prof, log, tmp, oidn, cases, save):
    """Every case of the profile: F12, orbit and mitigations into ``cases`` (name -> figures); ``save()``
    after each case (a long run keeps what it has)."""
    cfg = prof["stability"]
    _warm_up(cfg, log)
    for spec in cfg["scenes"]:
        name = scene_name(spec)
        t0 = time.perf_counter()
        case = stress.case_of(name)
        entry = {"spec": spec, "failure": stress.CASES[case]["failure"] if case else None}
        entry["f12"], f12_mit = bench_f12(spec, cfg, prof, log, tmp, oidn)
        entry["orbit"], orbit_mit = bench_orbit(spec, cfg, prof, log, tmp, oidn)
        entry["motion"] = entry["orbit"]["motion"]
        entry["mitigations"] = {m: {**_mitigation_settings(m), "f12": f12_mit.get(m), "orbit": orbit_mit[m]}
                                for m in cfg["mitigations"]}
        entry["seconds"] = time.perf_counter() - t0
        cases[name] = entry
        log(f"{name} stability done in {entry['seconds']:.0f} s")
        save()
    return cases


def _mitigation_settings(name):
    """What the toggled run changed: its state ("on" / "off") and the settings it overrode."""
    state, rt_over, ilv_over = toggled(name)
    return {"state": state, "render_settings": rt_over, "ilv_settings": ilv_over}
