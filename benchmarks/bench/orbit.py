"""The orbit part: an orbit through the viewport session per scene, beside Cycles restarting every frame."""
from __future__ import annotations

import numpy as np

from ilv_engine.ilv import ILVSettings
from ilv_engine.camera import orbit_cameras
from ilv_engine.session import ViewportSession
from ilv_engine.settings import RenderSettings

from .common import cycles, errors, export, load, median, reference_frames, set_camera, view_reference


def bench_orbit(name, prof, log, tmp, oidn):
    """Per-frame time (every frame) and error (at the reference frames) of rt, rc, ilv and Cycles 1 spp."""
    cfg = prof["orbit"]
    res, frames = cfg["resolution"], cfg["frames"]
    scene = load(name, res)
    model = export()
    cams = orbit_cameras(model.camera, model, frames, cfg["degrees"])
    ref_frames = reference_frames(frames, cfg["reference_every"])
    refs, ref_meta = {}, []
    for k in ref_frames:
        refs[k], meta = view_reference(name, scene, cams[k], cfg["reference_samples"], tmp)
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
                p.update(errors(np.array(r.image, copy=True), refs[k]))
            pts.append(p)
        session.close()
        curves[method] = pts
        log(f"{name} orbit {method}: first {pts[0]['ms']:.0f} ms, next median "
            f"{median([p['ms'] for p in pts[1:]]) or 0:.0f} ms")
    variants = [("cycles_1spp", False)] + ([("cycles_1spp_oidn", True)] if oidn.get("available") else [])
    for label, denoise in variants:
        pts = []
        for k, cam in enumerate(cams):
            set_camera(scene, cam)
            img, sec = cycles(scene, tmp, 1, denoise, seed=k + 1)
            p = {"frame": k, "ms": 1000 * sec, "pixels": res * res}
            if k in refs:
                p.update(errors(img, refs[k]))
            pts.append(p)
        curves[label] = pts
        log(f"{name} orbit {label}: median {median([p['ms'] for p in pts]):.0f} ms")
    return {"resolution": [res, res], "frames": frames, "degrees": cfg["degrees"], "fraction": cfg["fraction"],
            "rt_frames": rt_frames, "render_settings": st.as_dict(),
            "ilv_settings": prof.get("ilv_settings", {}) or "defaults",
            "reference": {"renderer": "cycles", "samples": cfg["reference_samples"], "seed": 0,
                          "every": cfg["reference_every"], "frames": ref_frames, "views": ref_meta},
            "cycles_note": "a fresh 1-sample render of each frame's view (seed = frame + 1), whole operator call",
            "curves": curves}
