"""Runs inside real Blender with its window (Xvfb): orbit the 3D view in Solid, ILV Preview and Cycles.

    DISPLAY=:99 blender -p 0 0 1280 800 SCENE.blend --python gui_script.py -- --out DIR [options]

Everything is driven by one timer (a generator yields the seconds to wait), so
Blender's event loop and drawing run normally in between. Per mode it maximizes
the 3D view (once), looks through a free perspective view placed at the scene
camera, switches the shading, waits for the first frame, orbits (a timer step
multiplies ``region_3d.view_rotation`` by a small rotation about world Z and tags a
redraw; out and back, so the view ends where it started), stops, lets the view
converge and takes screenshots (``xwd``) at the first frame, mid-orbit and when
converged.

Measured: viewport redraws (a POST_PIXEL draw handler), the ILV engine's
``view_draw`` time (the installed extension's ViewportController.view_draw is
wrapped), the distinct ILV images shown, an independent UI timer's rate and
largest gap, the orbit steps' rate. After convergence the engine's latest linear
float image is saved as .npy with the camera it was rendered for (JSON), so
the host can render that view headless and compare in linear float.

Writes DIR/gui.json; prints lines starting with ILV-HARNESS.
"""
import argparse
import importlib
import json
import math
import os
import subprocess
import sys
import time
import traceback

import bpy
from mathutils import Quaternion, Vector

now = time.perf_counter


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    p = argparse.ArgumentParser(prog="gui_script.py")
    p.add_argument("--out", required=True)
    p.add_argument("--modes", default="solid,ilv,cycles,solid2",
                   help="solid2 = Solid again at the end (the reported ILV / Solid rate ratios use the mean of "
                        "both Solid orbits: the machine's load drifts)")
    p.add_argument("--steps", type=int, default=30, help="orbit steps (half out, half back)")
    p.add_argument("--step-ms", type=float, default=50.0, help="asked interval between orbit steps")
    p.add_argument("--step-deg", type=float, default=1.0)
    p.add_argument("--startup-s", type=float, default=5.0)
    p.add_argument("--first-timeout-s", type=float, default=90.0, help="ILV: wait this long at most for a first image")
    p.add_argument("--converge-s", type=float, default=30.0, help="ILV: wait this long at most for 'converged'")
    p.add_argument("--cycles-converge-s", type=float, default=8.0)
    p.add_argument("--pixel-size", default="AUTO", choices=["AUTO", "1", "2", "4", "8"],
                   help="ILV viewport_pixel_size (the region / N is rendered; AUTO: Blender's interface pixel size, "
                        "1 in this window)")
    p.add_argument("--budget-ms", type=float, default=100.0,
                   help="ILV: the viewport's Frame Time budget (Budget: Time per Frame); 0: the scene's own "
                        "budget (Share of Pixels, 8 %%)")
    p.add_argument("--ui-timer-ms", type=float, default=20.0)
    p.add_argument("--f12", default="", help="also render F12 (ILV) from the window and write_still to this path")
    p.add_argument("--edit-object", default="",
                   help="ILV: after converging, move this object by --edit-dx in x, then back (a scene edit)")
    p.add_argument("--edit-dx", type=float, default=0.5)
    p.add_argument("--no-screenshots", action="store_true")
    p.add_argument("--no-ilv-workaround", action="store_true",
                   help="do not re-post a scene model the viewport worker dropped (see wrap_ilv)")
    return p.parse_args(argv)


ARGS = parse_args()
os.makedirs(ARGS.out, exist_ok=True)
REPORT = {"blender": bpy.app.version_string, "file": bpy.data.filepath, "args": vars(ARGS), "modes": {},
          "errors": [], "engine_defects": [], "screenshots": {}}
REDRAWS = []           # perf_counter of every 3D-view redraw (POST_PIXEL)
UI_TICKS = []          # perf_counter of every firing of the independent UI timer
DRAWS = []             # (start, seconds, image version drawn) of ILV's ViewportController.view_draw
UPDATES = []           # (start, seconds) of ILV's ViewportController.view_update
STATE = {"controller": None, "quit": False}


def say(msg):
    print("ILV-HARNESS", msg, flush=True)


# -- measurement hooks ---------------------------------------------------------------------
def post_pixel():
    REDRAWS.append(now())


def ui_tick():
    UI_TICKS.append(now())
    return None if STATE["quit"] else ARGS.ui_timer_ms / 1000.0


def find_installed_viewport_module():
    for name, mod in list(sys.modules.items()):
        if name.startswith("bl_ext.") and name.endswith(".ilv_engine.blender.viewport"):
            return name, mod
    return None, None


def worker_waiting(worker):
    """The worker thread sits in its loop's ``_wake.wait`` (Event.wait -> Condition.wait), doing nothing:
    read from its stack, so that a worker slowed down by the machine's load is not taken for one that
    dropped its scene."""
    thread = getattr(worker, "_thread", None)
    frame = sys._current_frames().get(getattr(thread, "ident", None))
    names = []
    while frame is not None and len(names) < 3:
        names.append(frame.f_code.co_name)
        frame = frame.f_back
    return names == ["wait", "wait", "_run"]


def wrap_ilv():
    name, vp = find_installed_viewport_module()
    REPORT["ilv_module"] = name
    REPORT["ilv_module_file"] = getattr(vp, "__file__", None)
    if vp is None:
        REPORT["errors"].append("the installed ILV Preview viewport module (bl_ext.*.ilv_engine.blender.viewport) is not loaded")
        return
    cls = vp.ViewportController
    orig_draw, orig_update = cls.view_draw, cls.view_update
    # the worker thread is core code (ilv_engine/worker.py, no bpy) that the viewport imports when it starts
    worker_mod = importlib.import_module(name[: -len(".blender.viewport")] + ".worker")
    REPORT["ilv_worker_module_file"] = getattr(worker_mod, "__file__", None)
    wcls = worker_mod.ViewportWorker
    orig_post = wcls.post

    # Harness bookkeeping on the worker (main thread only): the last scene model posted, and
    # whether the worker ever started to make its session. A worker that was handed a scene
    # before its first camera but never makes a session dropped that scene (it would show
    # nothing, ever); that is recorded as an engine defect and, unless --no-ilv-workaround,
    # the same model is posted once more so that the rest of the run measures something.
    def post(self, camera=None, scene=None, **options):
        h = self.__dict__.setdefault("_harness", {"scene": None, "making": False, "reposted": 0, "camera": None})
        if camera is not None:
            h["camera"] = camera  # the newest camera handed to the worker: what its images are rendered for
        if scene is not None:
            h["scene"] = scene
            if not getattr(self, "_harness_wrapped_make", False):
                make = self._make_session

                def make_session(model, _make=make, _h=h):
                    _h["making"] = True
                    return _make(model)

                self._make_session = make_session
                self._harness_wrapped_make = True
        return orig_post(self, camera=camera, scene=scene, **options)

    def check_dropped(worker):
        h = getattr(worker, "_harness", None)
        if h is None or h["scene"] is None or h["making"] or getattr(worker, "session", None) is not None:
            return
        wake = getattr(worker, "_wake", None)
        if getattr(worker, "_scene", None) is not None or h["camera"] is None or (wake is not None and wake.is_set()):
            return  # the scene (or a camera) is still waiting to be picked up
        if not worker_waiting(worker):
            h["dropped_at"] = None  # busy with the scene it picked up (numba's import, a first compile: load-bound)
            return
        if h.get("dropped_at") is None:
            h["dropped_at"] = now()
            return
        if now() - h["dropped_at"] < 0.5 or h["reposted"]:
            return
        msg = ("ILV viewport worker dropped the scene model posted by view_update before the first camera: "
               "after ViewportWorker.post(scene=...) and then post(camera=...) from view_draw, worker.session "
               "stays None, worker.version stays 0 and nothing is drawn (ilv_engine/worker.py "
               "ViewportWorker._run clears self._scene, then skips the frame because the camera is None)")
        if msg not in REPORT["engine_defects"]:
            REPORT["engine_defects"].append(msg)
            say("ENGINE DEFECT: " + msg)
        if not ARGS.no_ilv_workaround:
            h["reposted"] += 1
            REPORT["ilv_workaround_reposts"] = REPORT.get("ilv_workaround_reposts", 0) + 1
            orig_post(worker, scene=h["scene"])

    def view_draw(self, engine, context, depsgraph):
        t0 = now()
        STATE["controller"] = self
        try:
            return orig_draw(self, engine, context, depsgraph)
        except Exception:
            REPORT["errors"].append("view_draw: " + traceback.format_exc())
            raise
        finally:
            tex = getattr(self, "texture", None)
            DRAWS.append((t0, now() - t0, getattr(tex, "version", -1) if tex is not None else -1))
            if getattr(self, "worker", None) is not None:
                check_dropped(self.worker)

    def view_update(self, engine, context, depsgraph):
        t0 = now()
        STATE["controller"] = self
        try:
            return orig_update(self, engine, context, depsgraph)
        except Exception:
            REPORT["errors"].append("view_update: " + traceback.format_exc())
            raise
        finally:
            UPDATES.append((t0, now() - t0))

    wcls.post = post
    cls.view_draw, cls.view_update = view_draw, view_update


# -- the window ----------------------------------------------------------------------------
def view3d():
    win = bpy.context.window_manager.windows[0]
    for area in win.screen.areas:
        if area.type == "VIEW_3D":
            region = next(r for r in area.regions if r.type == "WINDOW")
            return win, area, region, area.spaces.active
    raise RuntimeError("no VIEW_3D area in the window")


def screenshot(tag):
    if ARGS.no_screenshots:
        return
    path = os.path.join(ARGS.out, tag + ".xwd")
    # asynchronous: xwd talks to the X server only, Blender keeps running
    p = subprocess.Popen(["xwd", "-root", "-silent", "-display", os.environ.get("DISPLAY", ":99"), "-out", path],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    REPORT["screenshots"][tag] = {"xwd": path, "t": now()}
    SHOTS.append(p)


SHOTS = []


def scene_centre(scene):
    lo, hi = Vector((1e30,) * 3), Vector((-1e30,) * 3)
    for ob in scene.objects:
        if ob.type != "MESH":
            continue
        for c in ob.bound_box:
            w = ob.matrix_world @ Vector(c)
            lo = Vector(map(min, lo, w))
            hi = Vector(map(max, hi, w))
    return (lo + hi) / 2 if lo.x <= hi.x else Vector((0, 0, 0))


def set_start_view(space):
    """A free perspective view at the scene camera, pivoting about the point in front of it nearest the scene centre."""
    scene = bpy.context.scene
    cam = scene.camera
    r3d = space.region_3d
    r3d.view_perspective = "PERSP"
    rot = cam.matrix_world.to_quaternion()
    eye = cam.matrix_world.translation.copy()
    fwd = rot @ Vector((0, 0, -1))
    d = max((scene_centre(scene) - eye).dot(fwd), 0.5)
    r3d.view_rotation = rot
    r3d.view_location = eye + fwd * d
    r3d.view_distance = d
    if cam.data.type == "PERSP":
        space.lens = cam.data.lens
    space.clip_start, space.clip_end = 0.01, 1000.0


def set_mode(space, mode):
    scene = bpy.context.scene
    if mode in ("solid", "solid2"):
        space.shading.type = "SOLID"
    elif mode == "ilv":
        scene.render.engine = "ILV_PREVIEW"
        scene.ilv_preview.viewport_pixel_size = ARGS.pixel_size
        if ARGS.budget_ms > 0:
            scene.ilv_preview.viewport_budget = "TIME"
            scene.ilv_preview.viewport_budget_ms = ARGS.budget_ms
        REPORT["pixel_size"] = {"property": ARGS.pixel_size,
                                "preferences_pixel_size": float(bpy.context.preferences.system.pixel_size)}
        space.shading.type = "RENDERED"
    elif mode == "cycles":
        scene.render.engine = "CYCLES"
        scene.cycles.device = "CPU"
        space.shading.type = "RENDERED"
    else:
        raise ValueError(mode)


def rate(ts, t0, t1):
    n = sum(1 for t in ts if t0 <= t <= t1)
    return n, n / max(t1 - t0, 1e-9)


def max_gap(ts, t0, t1):
    sel = [t0] + [t for t in ts if t0 <= t <= t1] + [t1]
    return max(b - a for a, b in zip(sel, sel[1:]))


def window_stats(t0, t1):
    n_redraw, redraw_hz = rate(REDRAWS, t0, t1)
    n_ui, ui_hz = rate(UI_TICKS, t0, t1)
    draws = [d for d in DRAWS if t0 <= d[0] <= t1]
    versions = sorted({d[2] for d in draws if d[2] >= 0})
    out = {"seconds": t1 - t0, "redraws": n_redraw, "redraw_hz": redraw_hz, "ui_timer_ticks": n_ui,
           "ui_timer_hz": ui_hz, "ui_timer_max_gap_s": max_gap(UI_TICKS, t0, t1),
           "redraw_max_gap_s": max_gap(REDRAWS, t0, t1)}
    if draws:
        ms = sorted(1000 * d[1] for d in draws)
        out.update({"view_draw_calls": len(draws), "view_draw_ms_mean": sum(ms) / len(ms),
                    "view_draw_ms_median": ms[len(ms) // 2], "view_draw_ms_max": ms[-1],
                    "ilv_images_shown": len(versions), "ilv_images_per_s": len(versions) / max(t1 - t0, 1e-9)})
    return out


def worker_state():
    c = STATE["controller"]
    w = getattr(c, "worker", None) if c is not None else None
    if w is None:
        return None
    image, version, stats = w.latest()
    return {"version": version, "idle": bool(w.idle), "error": w.error, "stats": stats,
            "has_image": image is not None, "session": getattr(w, "session", None) is not None}


def dump_ilv(tag):
    """The engine's latest linear float image (.npy) and the camera it was rendered for (JSON)."""
    import numpy as np
    c = STATE["controller"]
    w = c.worker
    image, version, stats = w.latest()
    cam = getattr(w, "_harness", {}).get("camera")
    info = {"version": version, "idle": bool(w.idle), "stats": stats, "error": w.error,
            "session": getattr(w, "session", None) is not None,
            # frames the worker computed for this (still) camera after its first: the host replays as many
            "still_frames": int(getattr(w, "_still_frames", -1))}
    if image is not None:
        np.save(os.path.join(ARGS.out, tag + ".npy"), np.asarray(image, np.float32))
        info["npy"] = tag + ".npy"
        info["shape"] = list(image.shape)
    if cam is not None:
        info["camera"] = {"width": int(cam.width), "height": int(cam.height), "is_ortho": bool(cam.is_ortho),
                          "view_matrix": np.asarray(cam.view_matrix).tolist(),
                          "projection_matrix": np.asarray(cam.projection_matrix).tolist()}
    _, _, region, space = view3d()
    r3d = space.region_3d
    info["rv3d"] = {"view_matrix": [list(r) for r in r3d.view_matrix],
                    "window_matrix": [list(r) for r in r3d.window_matrix],
                    "is_perspective": bool(r3d.is_perspective)}
    info["region"] = {"x": region.x, "y": region.y, "width": region.width, "height": region.height}
    return info


def edit_phase(area, rec):
    """Move ``--edit-object`` by ``--edit-dx`` in x while the ILV view runs, then back: each edit must
    reach the worker's session as an edit of that object alone (``update_scene``), keep part of
    the cache, and be followed by a new image."""
    obj = bpy.data.objects.get(ARGS.edit_object)
    if obj is None:
        REPORT["errors"].append(f"edit: no object {ARGS.edit_object!r}")
        return
    w = STATE["controller"].worker
    sess = w.session
    seen = []
    orig = sess.update_scene

    def update_scene(scene, _orig=orig):
        e = _orig(scene)
        seen.append({"t": now(), "full": bool(e.full), "reason": e.reason, "objects": list(e.objects),
                     "points_kept": int(e.points_kept), "points_dropped": int(e.points_dropped),
                     "records_dropped": int(e.records_dropped)})
        return e

    sess.update_scene = update_scene
    out = rec["edit"] = {"object": ARGS.edit_object, "dx": ARGS.edit_dx, "edits": seen}
    try:
        for k, dx in enumerate((ARGS.edit_dx, -ARGS.edit_dx)):
            v0, n_up, t0 = w.latest()[1], len(UPDATES), now()
            obj.location.x += dx
            area.tag_redraw()
            while now() - t0 < 20.0 and not (len(seen) > k and w.latest()[1] > v0 and
                                              any(d[0] > seen[k]["t"] for d in DRAWS)):
                yield 0.1
            step = out.setdefault("steps", [])
            step.append({"view_update_ms": 1000 * max((u[1] for u in UPDATES[n_up:]), default=0.0),
                         "seen": len(seen) > k,
                         "image_after_s": next((d[0] - t0 for d in DRAWS if len(seen) > k and d[0] > seen[k]["t"]
                                                and d[2] > v0), None)})
            yield 1.5
            if k == 0:
                screenshot("ilv_after_edit")
                yield 0.5
    finally:
        sess.update_scene = orig
    say("edit: " + json.dumps(out, default=str))


def settings_phase(area, rec):
    """Change a render setting (Light Samples) in the window while the ILV view runs, then set it
    back: each change must reach the worker's session on the next update (settings are live, as
    in Cycles: ``view_update`` re-reads them) and be followed by a new image."""
    props = bpy.context.scene.ilv_preview
    w = STATE["controller"].worker
    out = rec["settings_change"] = {"steps": []}
    start = int(props.light_samples)
    for value in (start + 3, start):
        v0, t0, n_up = w.latest()[1], now(), len(UPDATES)
        props.light_samples = value
        area.tag_redraw()
        applied = None
        while now() - t0 < 20.0:
            sess = w.session
            if applied is None and sess is not None and sess.settings.light_samples == value:
                applied = now() - t0
            if applied is not None and w.latest()[1] > v0 and any(d[0] > t0 + applied and d[2] > v0 for d in DRAWS):
                break
            yield 0.1
        out["steps"].append({"light_samples": value, "applied_s": applied, "view_updates": len(UPDATES) - n_up,
                             "image_after_s": next((d[0] - t0 for d in DRAWS
                                                    if applied is not None and d[0] > t0 + applied and d[2] > v0),
                                                   None)})
        yield 1.0
    say("settings: " + json.dumps(out, default=str))


# -- the run -------------------------------------------------------------------------------
def run():
    yield ARGS.startup_s
    win, area, region, space = view3d()
    REPORT["window"] = {"width": win.width, "height": win.height}
    with bpy.context.temp_override(window=win, area=area, region=region):
        bpy.ops.screen.screen_full_area(use_hide_panels=True)
    yield 1.0
    win, area, region, space = view3d()
    space.overlay.show_overlays = False
    space.show_gizmo = False
    REPORT["region"] = {"x": region.x, "y": region.y, "width": region.width, "height": region.height}
    REPORT["window"] = {"width": win.width, "height": win.height}
    say(f"window {win.width}x{win.height}, 3D view region {region.width}x{region.height} at ({region.x},{region.y})")
    SpaceView = bpy.types.SpaceView3D
    handle = SpaceView.draw_handler_add(post_pixel, (), "WINDOW", "POST_PIXEL")
    bpy.app.timers.register(ui_tick, first_interval=ARGS.ui_timer_ms / 1000.0)
    wrap_ilv()
    yield 0.5

    for mode in [m for m in ARGS.modes.split(",") if m]:
        say(f"mode {mode}")
        rec = REPORT["modes"][mode] = {}
        win, area, region, space = view3d()
        set_start_view(space)
        area.tag_redraw()
        yield 0.5
        t_switch = now()
        n_draw0 = len(DRAWS)
        set_mode(space, mode)
        area.tag_redraw()
        # the first frame
        if mode == "ilv":
            while now() - t_switch < ARGS.first_timeout_s:
                if any(d[2] >= 1 for d in DRAWS[n_draw0:]):
                    break
                yield 0.1
            first = next((d for d in DRAWS[n_draw0:] if d[2] >= 1), None)
            rec["first_image_s"] = (first[0] - t_switch) if first else None
            rec["first_view_update_ms"] = 1000 * UPDATES[-1][1] if UPDATES else None
            if first is None:
                REPORT["errors"].append(f"ILV showed no image within {ARGS.first_timeout_s} s")
            yield 1.0
        else:
            yield 3.0
        screenshot(f"{mode}_first")
        yield 0.5
        # the orbit: out and back about world Z through the view's pivot
        half = ARGS.steps // 2
        q_step = Quaternion((0.0, 0.0, 1.0), math.radians(ARGS.step_deg))
        q_back = Quaternion((0.0, 0.0, 1.0), math.radians(-ARGS.step_deg))
        r3d = space.region_3d
        t0 = now()
        step_times = []
        for k in range(ARGS.steps):
            r3d.view_rotation = (q_step if k < half else q_back) @ r3d.view_rotation
            area.tag_redraw()
            step_times.append(now())
            if k == half - 1:
                screenshot(f"{mode}_mid")
            yield ARGS.step_ms / 1000.0
        t1 = now()
        rec["orbit"] = window_stats(t0, t1)
        rec["orbit"]["steps"] = ARGS.steps
        rec["orbit"]["steps_per_s"] = ARGS.steps / (t1 - t0)
        rec["orbit"]["asked_steps_per_s"] = 1000.0 / ARGS.step_ms
        say(f"{mode} orbit: " + json.dumps({k: round(v, 3) if isinstance(v, float) else v
                                             for k, v in rec["orbit"].items()}))
        # converge
        t_stop = now()
        if mode == "ilv":
            while now() - t_stop < ARGS.converge_s:
                ws = worker_state()
                if ws and ws["idle"]:
                    break
                yield 0.25
            rec["converge_s"] = now() - t_stop
            ws = worker_state()
            rec["converged"] = bool(ws and ws["idle"])
            yield 1.0  # the last image drawn
        elif mode == "cycles":
            yield ARGS.cycles_converge_s
        else:
            yield 1.0
        rec["still"] = window_stats(t_stop, now())
        if mode == "ilv" and STATE["controller"] is not None:
            rec["final"] = dump_ilv("ilv_converged")
        screenshot(f"{mode}_converged")
        if mode == "ilv" and ARGS.edit_object and STATE["controller"] is not None:
            yield 0.5
            yield from edit_phase(area, rec)
        if mode == "ilv" and STATE["controller"] is not None:
            yield 0.5
            yield from settings_phase(area, rec)
        rec["region"] = {"x": region.x, "y": region.y, "width": region.width, "height": region.height}
        yield 0.5
        space.shading.type = "SOLID"  # frees the render engine
        area.tag_redraw()
        yield 1.0

    if ARGS.f12:
        say("F12 (ILV) from the window")
        scene = bpy.context.scene
        scene.render.engine = "ILV_PREVIEW"
        scene.render.filepath = ARGS.f12
        t = now()
        try:
            res = bpy.ops.render.render(write_still=True)
            REPORT["f12"] = {"result": sorted(res), "seconds": now() - t, "filepath": ARGS.f12}
        except Exception:
            REPORT["errors"].append("F12: " + traceback.format_exc())
        yield 0.5

    SpaceView.draw_handler_remove(handle, "WINDOW")


GEN = run()


def finish():
    STATE["quit"] = True
    for p in SHOTS:
        try:
            _, err = p.communicate(timeout=20)
            if p.returncode:
                REPORT["errors"].append(f"xwd failed: {err.decode(errors='replace')[-300:]}")
        except subprocess.TimeoutExpired:
            p.kill()
            REPORT["errors"].append("xwd timed out")
    REPORT["redraws_total"] = len(REDRAWS)
    REPORT["ui_ticks_total"] = len(UI_TICKS)
    REPORT["view_draw_total"] = len(DRAWS)
    REPORT["view_update_total"] = len(UPDATES)
    with open(os.path.join(ARGS.out, "gui.json"), "w") as f:
        json.dump(REPORT, f, indent=2, default=str)
    say("done, errors: %d" % len(REPORT["errors"]))
    bpy.ops.wm.quit_blender()


def driver():
    try:
        return next(GEN)
    except StopIteration:
        pass
    except Exception:
        REPORT["errors"].append("gui script: " + traceback.format_exc())
        traceback.print_exc()
    try:
        finish()
    except Exception:
        traceback.print_exc()
        os._exit(3)
    return None


bpy.app.timers.register(driver, first_interval=0.1)
say(f"gui script registered in Blender {bpy.app.version_string}")
