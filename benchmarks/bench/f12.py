"""The F12 part: error of a whole image against its wall time, per scene (relMSE eps 0.01, HDR-FLIP)."""
from __future__ import annotations

import time

from ilv_engine.blender import reference
from ilv_engine.blender.scenes import load_scene
from ilv_engine.ilv import ILVSettings
from ilv_engine.integrator import RenderContext
from ilv_engine.methods import render
from ilv_engine.settings import RenderSettings

from .common import cycles, errors, export, load


def bench_f12(name, prof, log, tmp, oidn):
    """Error against time of whole images (RT ladder, ILV ladder, Cycles +- OIDN) against one Cycles reference."""
    cfg = prof["f12"]
    res, spp = cfg["resolution"], cfg["reference_samples"]
    key = reference.reference_key(name, res, res, spp)
    ref, ref_stats = reference.cached_reference(name, (res, res), spp, load_scene)
    cached = ref_stats["cached"]
    log(f"{name} f12 reference {spp} spp ({'cached' if cached else 'rendered'}, {ref_stats.get('seconds', 0):.1f} s)")
    scene = load(name, res)
    model = export()
    curves = {"rt": [], "ilv": [], "cycles": [], "cycles_oidn": []}

    def run(method, st, ilv=None):
        ctx = RenderContext.build(model)
        t0 = time.perf_counter()
        result, _ = render(ctx, model.camera, st, method, ilv_settings=ilv)
        seconds = time.perf_counter() - t0
        point = {"seconds": seconds, "rays": result.stats.get("rays")}
        point.update(errors(result.combined, ref))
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
        img, sec = cycles(scene, tmp, s, False, seed)
        curves["cycles"].append({"label": f"{s} spp", "samples": s, "seconds": sec, **errors(img, ref)})
        if oidn.get("available"):
            dimg, dsec = cycles(scene, tmp, s, True, seed)
            curves["cycles_oidn"].append({"label": f"{s} spp + OIDN", "samples": s, "seconds": dsec,
                                          **errors(dimg, ref)})
        log(f"{name} f12 cycles {s} spp: {sec:.2f} s relMSE {curves['cycles'][-1]['relmse']:.4f}")
    if not oidn.get("available"):
        del curves["cycles_oidn"]
    return {"resolution": [res, res], "triangles": model.triangle_count,
            "reference": {"renderer": "cycles", "device": "CPU", "samples": spp, "seed": 0,
                          "seconds": ref_stats.get("seconds"), "cached": cached, "key": key,
                          "denoise": False, "adaptive_sampling": False},
            "cycles_seed": seed, "curves": curves}
