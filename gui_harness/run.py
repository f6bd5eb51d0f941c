"""GUI harness: the built extension zips in real Blender 4.3 with its window (Xvfb + Mesa llvmpipe, in a Debian trixie root).

    make gui-test                      # = .venv/bin/python gui_harness/run.py
    .venv/bin/python gui_harness/run.py [--out out/gui] [--scenes a,b] [--root DIR] [--quick]

Steps (every subprocess has a timeout; Xvfb and Blender are killed and the root's
/proc, /sys and /dev mounts are unmounted at the end, also on failure):

1. the root (``gui_harness/root.py``: debootstrap + apt, cached in
   ``$ILV_GUI_ROOT`` or /var/cache/ilv-preview/trixie-root, a stamp file);
2. ``blender --command extension validate`` on each platform's zip,
   dist/ilv_preview-VERSION-PLATFORM.zip (tools/build_extension.py, run if one is
   missing or with --build; each must hold only its platform's wheels), then Blender's
   own ``extension install-file -r user_default -e`` of the linux-x64 one; preferences: no splash; a check
   that the add-on is enabled, the ILV_PREVIEW engine registered and embreex imports;
   that the bundled numba runs the compiled kernels (the same result as their numpy form); one
   small viewport session (the startup cube) compiles the viewport's kernels into the extension's
   cache (``extension.viewport_warmup_s``), so that no window run waits for numba;
3. each sample scene's .blend built by that Blender (sample_scenes builders);
4. per scene, the window (``gui_script.py``): Solid, ILV Preview and Cycles orbits,
   rates, view_draw times, screenshots, the converged ILV image as .npy;
   F12 from the window for the scenes in --f12-scenes;
5. per scene ``blender -b SCENE.blend -E ILV_PREVIEW -o OUT -F OPEN_EXR -f 1``;
6. on the host (.venv, bpy 5.0.1): the same view replayed through ViewportSession
   (two seeds: the second gives the noise floor) and the project's command line
   ``python -m ilv_engine render SCENE.blend --method ilv --resolution W H``;
7. checks and ``OUT/report.json`` + screenshots (PNG); a summary is printed.
Exit status 0 when every check passed, 1 otherwise, 2 when the harness itself failed.

Timing is reported, not compared: the rates while orbiting (ILV and Cycles against
Solid in the same run), view_draw times, the time to a first image or to converge are
figures in report.json. A check whose outcome moves with the machine's load cannot
gate CI (a run failed at ILV/Solid 0.78 against 0.8 while another process used a
core), so the only timing gates are hard floors with a wide margin: the UI never
stalls for longer than ``TOL["ui_stall_s"]`` while the ILV view orbits or converges
(or twice Solid's own longest stall in the same run, on a machine so loaded that
Solid stalls longer), and the waits for a first image (90 s) or an edit's image
(20 s) are many times their usual length (seconds).
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time
import tomllib

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(REPO, "tools"))

import root as rootmod  # noqa: E402
from build_extension import wheels_for, zip_name  # noqa: E402
from root import log  # noqa: E402

SCENES = ["cornell_box_1", "cornell_box_2", "sphere_flake_1", "sphere_flake_3"]
PLATFORM = "linux-x64"           # the root's Blender: the zip that is installed
STAGE = "/work/ilv"              # inside the root
XDISPLAY = ":99"
SCREEN = (1280, 800)
LOG_ERROR_PATTERNS = [r"Traceback \(most recent call last\)", r"^Error:", r"ERROR", r"ILV Preview viewport:",
                      r"draw failed", r"Segmentation fault", r"Fatal Python error", r"Exception",
                      r"ILV Preview: viewport update failed"]
LOG_IGNORE = [r"Read blend", r"AL lib", r"ALSA", r"Unable to open a display", r"Color management:",
              r"Saved session recovery", r"libEGL warning", r"Warning: could not", r"Blender quit"]

# tolerances (stated in report.json)
TOL = {
    # converged viewport image vs the headless replay of the same view with as many still frames as the
    # window's worker computed (linear float, as means of block_px x block_px blocks): relMSE within
    # max(factor x the replay-vs-replay noise floor (seeds 0 and 1), floor_min) where the window's view
    # converged, and the mean within +-mean_rel always
    "view_relmse_factor": 3.0, "view_relmse_min": 0.001, "view_mean_rel": 0.03, "view_block_px": 4,
    # the screen (8-bit, sRGB display through Blender's colour management, view transform Standard)
    # vs the engine's float image encoded to sRGB, at texel centres: mean absolute difference
    "screen_mad_8bit": 4.0,
    # F12 (blender -b, and the window's F12) vs `python -m ilv_engine render` (same seed 0, same .blend)
    "f12_relmse": 0.02, "f12_mean_rel": 0.03,
    # responsiveness, a hard floor: the longest gap between two firings of a 20 ms UI timer, and between
    # two redraws while orbiting (each orbit step asks for one), with the ILV view orbiting and then
    # converging, at most ui_stall_s, or ui_stall_vs_solid x Solid's own longest gap in the same run
    # where the machine is so loaded that Blender's Solid view stalls longer (6 processes a core:
    # Solid 2.3 s, ILV 1.8 s). Seen on an idle machine: ILV 0.15-0.27 s, Solid 0.2-0.5 s (the sphere
    # flakes, whose geometry llvmpipe draws). The ILV / Solid rate ratios are figures, not checks
    "ui_stall_s": 1.0, "ui_stall_vs_solid": 2.0,
    # a screenshot's viewport region is "not blank" if its 8-bit standard deviation exceeds this
    "blank_std": 2.0,
}


def parse_args():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=os.path.join(REPO, "out", "gui"))
    p.add_argument("--root", help=f"Blender root (default $ILV_GUI_ROOT or {rootmod.DEFAULT_ROOT})")
    p.add_argument("--zip", help=f"the {PLATFORM} zip to validate and install, alone "
                                 "(default: every platform's dist/ilv_preview-VERSION-PLATFORM.zip validated, "
                                 f"the {PLATFORM} one installed)")
    p.add_argument("--build", action="store_true",
                   help="rebuild the zips with tools/build_extension.py first (without --zip)")
    p.add_argument("--scenes", default=",".join(SCENES))
    p.add_argument("--resolution", type=int, nargs=2, default=(128, 128), metavar=("W", "H"),
                   help="F12 resolution of the .blend files")
    p.add_argument("--f12-scenes", default="cornell_box_1", help="scenes that also render F12 from the window")
    p.add_argument("--edit-scenes", default="cornell_box_1:Short Block",
                   help="scene:object pairs (comma-separated) whose ILV run moves the object and back")
    p.add_argument("--python", default=os.path.join(REPO, ".venv", "bin", "python"),
                   help="the host Python with bpy 5.0.1 (headless renders)")
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--step-ms", type=float, default=50.0)
    p.add_argument("--step-deg", type=float, default=1.0)
    p.add_argument("--converge-s", type=float, default=30.0,
                   help="ILV: the fixed wait after the orbit (ends early when the worker reports converged)")
    p.add_argument("--cycles-converge-s", type=float, default=5.0)
    p.add_argument("--pixel-size", default="AUTO", choices=["AUTO", "1", "2", "4", "8"],
                   help="the scene's ILV Preview viewport Pixel Size (AUTO: Blender's interface pixel size, 1 in "
                        "the 1280 x 800 Xvfb window: the viewport renders the region's own resolution)")
    p.add_argument("--budget-ms", type=float, default=100.0,
                   help="the ILV viewport's Frame Time budget (the 3D view at its native ~1280 x 800 pixels: a "
                        "Share of Pixels of 8 %% is 80 000 shaded pixels a frame, whose first image took over 90 s "
                        "on two loaded cores); 0: the scene's Share of Pixels. The headless replay uses the same")
    p.add_argument("--gui-timeout", type=int, default=420, help="seconds per scene's window run")
    p.add_argument("--render-timeout", type=int, default=600)
    p.add_argument("--no-ilv-workaround", action="store_true",
                   help="pass --no-ilv-workaround to the gui script (see gui_script.py wrap_ilv)")
    p.add_argument("--quick", action="store_true", help="one scene, shorter orbit and waits (a smoke test)")
    args = p.parse_args()
    if args.quick:
        args.scenes, args.steps, args.converge_s, args.cycles_converge_s = "cornell_box_1", 20, 30.0, 4.0
    args.scenes = [s for s in args.scenes.split(",") if s]
    args.f12_scenes = [s for s in args.f12_scenes.split(",") if s]
    return args


# -- helpers ------------------------------------------------------------------------------
class Runner:
    def __init__(self, root, logdir):
        self.root = root
        self.logdir = logdir
        self.records = []

    def blender(self, name, argv, timeout, env=None):
        """Run ``blender ARGV`` in the root; stdout+stderr to LOGDIR/NAME.log. Returns (rc, text, seconds)."""
        return self.chroot(name, ["blender"] + list(argv), timeout, env)

    def chroot(self, name, argv, timeout, env=None):
        path = os.path.join(self.logdir, name + ".log")
        t0 = time.time()
        with open(path, "wb") as f:
            p = subprocess.Popen(rootmod.chroot_cmd(self.root, argv, env), stdout=f, stderr=subprocess.STDOUT,
                                 start_new_session=True)
            try:
                rc = p.wait(timeout)
            except subprocess.TimeoutExpired:
                rootmod.kill_group(p)
                rc = "timeout"
            except BaseException:  # Ctrl-C: no Blender left running in the root
                rootmod.kill_group(p)
                raise
        dt = time.time() - t0
        text = open(path, "rb").read().decode(errors="replace")
        self.records.append({"name": name, "argv": argv, "rc": rc, "seconds": round(dt, 1), "log": path})
        log(f"{name}: rc={rc} in {dt:.1f} s")
        return rc, text, dt


def log_errors(text):
    out = []
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if any(re.search(p, line) for p in LOG_IGNORE):
            continue
        if any(re.search(p, line) for p in LOG_ERROR_PATTERNS):
            out.append("\n".join(lines[i:i + 12]) if "Traceback" in line else line)
    return out


def read_ppm(path):
    import numpy as np  # noqa: PLC0415

    data = open(path, "rb").read()
    m = re.match(rb"P6\s+(?:#[^\n]*\n\s*)*(\d+)\s+(?:#[^\n]*\n\s*)*(\d+)\s+(?:#[^\n]*\n\s*)*(\d+)\s", data)
    w, h, mx = map(int, m.groups())
    return np.frombuffer(data[m.end():m.end() + w * h * 3], np.uint8).reshape(h, w, 3)


def srgb8(linear):
    import numpy as np  # noqa: PLC0415

    x = np.clip(np.nan_to_num(linear), 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return s * 255.0


def crop(img, region, window):
    """The viewport region of a screenshot (region in window coordinates, origin bottom left)."""
    h_win = window["height"]
    y0 = h_win - (region["y"] + region["height"])
    return img[y0:y0 + region["height"], region["x"]:region["x"] + region["width"]]


def check(report, name, ok, detail):
    report["checks"][name] = {"ok": bool(ok), "detail": detail}


def rel(a, b):
    return abs(a / b - 1.0) if b else float("inf")


# -- the phases ---------------------------------------------------------------------------
def stage(root, zips, args):
    st = os.path.join(root, STAGE.lstrip("/"))
    if os.path.exists(st):
        shutil.rmtree(st)
    os.makedirs(os.path.join(st, "src"))
    for zip_path in zips.values():
        shutil.copy(zip_path, os.path.join(st, os.path.basename(zip_path)))
    for f in ("gui_script.py", "build_blend.py"):
        shutil.copy(os.path.join(HERE, f), st)
    shutil.copytree(os.path.join(REPO, "sample_scenes"), os.path.join(st, "src", "sample_scenes"),
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    mtab = os.path.join(root, "etc", "mtab")
    if not os.path.lexists(mtab):
        os.symlink("/proc/self/mounts", mtab)
    return st


CHECK_INSTALL = r"""
import bpy, json, sys, addon_utils
p = bpy.context.preferences
p.view.show_splash = False
bpy.ops.wm.save_userpref()
out = {"addons": sorted(k for k in p.addons.keys() if "ilv" in k),
       "engines": sorted(getattr(c, "bl_idname", "?") for c in bpy.types.RenderEngine.__subclasses__()),
       "splash": p.view.show_splash}
mods = [m for m in sys.modules if m.startswith("bl_ext.") and m.endswith("ilv_preview")]
out["module"] = mods
if mods:
    out["module_file"] = sys.modules[mods[0]].__file__
try:
    import embreex, numpy as np
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh
    sc = rtcs.EmbreeScene()
    tri = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], np.float32)
    TriangleMesh(sc, tri)
    res = sc.run(np.array([[0.2, 0.2, 1.0]], np.float32), np.array([[0, 0, -1.0]], np.float32), output=1)
    out["embreex"] = {"file": embreex.__file__, "tfar": float(res["tfar"][0])}
except Exception as exc:
    out["embreex"] = {"error": repr(exc)}
try:  # the compiled kernels: numba from the bundled wheels, against the classic loop
    import importlib, time
    jit = importlib.import_module(mods[0] + ".ilv_engine.jit")
    dither = importlib.import_module(mods[0] + ".ilv_engine.render_cache.dither")
    v = np.random.default_rng(0).random((24, 32)) * 0.3
    w = v.astype(np.float64).copy()  # Floyd & Steinberg's error diffusion, the classic loop
    a = np.zeros(w.shape, bool)
    for y in range(w.shape[0]):
        for x in range(w.shape[1]):
            a[y, x] = on = w[y, x] >= 0.5
            e = w[y, x] - on
            if x + 1 < w.shape[1]:
                w[y, x + 1] += e * 7 / 16
            if y + 1 < w.shape[0]:
                if x > 0:
                    w[y + 1, x - 1] += e * 3 / 16
                w[y + 1, x] += e * 5 / 16
                if x + 1 < w.shape[1]:
                    w[y + 1, x + 1] += e / 16
    t0 = time.perf_counter()
    b = dither.error_diffusion(v)
    out["jit"] = {"status": jit.status(), "same": bool((a == b).all()), "first_call_s": round(time.perf_counter() - t0, 2)}
    import numba
    out["jit"]["numba_file"] = numba.__file__
except Exception as exc:
    out["jit"] = {"error": repr(exc)}
try:  # the viewport's first session after an install compiles its kernels into the extension's cache
    # (a minute and more on two loaded cores, before a first image): done once here, on the startup
    # file's cube, moving then still, so that every window run measures the viewport, not numba
    import time
    ext = mods[0] + ".ilv_engine"
    export = importlib.import_module(ext + ".blender.export")
    props = importlib.import_module(ext + ".blender.properties")
    session_mod = importlib.import_module(ext + ".session")
    vp = importlib.import_module(ext + ".blender.viewport")
    scene = bpy.context.scene
    dg = bpy.context.evaluated_depsgraph_get()
    st, method, ilv = props.session_settings(scene, viewport=True)
    session = session_mod.ViewportSession(export.export_scene(dg, camera=False), st, method, ilv, budget_ms=100.0,
                                          progressive=True, records_per_frame=vp.VIEWPORT_RECORDS_PER_FRAME)
    cam = scene.camera
    t0 = time.perf_counter()
    for k in range(4):  # a first frame, a moved camera, then still frames
        view = cam.matrix_world.inverted()
        view[0][3] += 0.05 * min(k, 1)
        session.step(export.camera_from_view(view, cam.calc_matrix_camera(dg, x=32, y=24), 32, 24, True))
    session.close()
    out["viewport_warmup_s"] = round(time.perf_counter() - t0, 2)
except Exception as exc:
    out["viewport_warmup_error"] = repr(exc)
print("ILV-HARNESS-INSTALL " + json.dumps(out))
"""


def zip_contents(path, platform):
    """A platform's zip: its size, its wheels, and the [build.generated] table of its manifest."""
    import zipfile  # noqa: PLC0415

    with zipfile.ZipFile(path) as z:
        wheels = sorted("./" + n for n in z.namelist() if n.endswith(".whl"))
        generated = tomllib.loads(z.read("blender_manifest.toml").decode()).get("build", {}).get("generated", {})
    return {"bytes": os.path.getsize(path), "wheels": wheels, "generated": generated,
            "only_its_wheels": bool(wheels) and wheels_for(wheels, platform) == wheels
            and generated.get("platforms") == [platform] and sorted(generated.get("wheels", [])) == wheels}


def validate(run, zips, report):
    """``extension validate`` on every platform's zip; each holds only its own platform's wheels."""
    rec = report["extension"]["zips"] = {}
    for platform, path in zips.items():
        name = os.path.basename(path)
        rc, text, _ = run.blender(f"validate_{platform}", ["--command", "extension", "validate", f"{STAGE}/{name}"],
                                  180)
        rec[platform] = zip_contents(path, platform) | {"zip": name, "validate_rc": rc,
                                                        "validate_output": text.strip()[-2000:]}
        rec[platform]["ok"] = rc == 0 and "Success" in text and rec[platform]["only_its_wheels"]
    check(report, "extension_validate", bool(rec) and all(r["ok"] for r in rec.values()),
          {p: {"zip": r["zip"], "MB": round(r["bytes"] / 1e6, 1), "wheels": len(r["wheels"]),
               "only_its_wheels": r["only_its_wheels"], "validate": r["validate_output"][-200:]}
           for p, r in rec.items()})


def install(run, st, zip_name, manifest, report):
    rec = report["extension"]
    rec["zip"] = zip_name
    rc, text, _ = run.blender("install", ["--command", "extension", "install-file", "-r", "user_default", "-e",
                                          f"{STAGE}/{zip_name}"], 300)
    rec["install"] = {"rc": rc, "output": text.strip()[-2000:]}
    installed = os.path.join(run.root, "root/.config/blender/4.3/extensions/user_default", manifest["id"])
    inst_manifest = {}
    if os.path.exists(os.path.join(installed, "blender_manifest.toml")):
        with open(os.path.join(installed, "blender_manifest.toml"), "rb") as f:
            inst_manifest = tomllib.load(f)
    rec["installed_dir"] = installed
    rec["installed_version"] = inst_manifest.get("version")
    check(report, "extension_install", rc == 0 and "nstalled" in text and inst_manifest.get("version") ==
          manifest["version"], text.strip()[-300:])
    with open(os.path.join(st, "check_install.py"), "w") as f:
        f.write(CHECK_INSTALL)
    rc, text, _ = run.blender("check_install", ["-b", "--python", f"{STAGE}/check_install.py"], 180)
    m = re.search(r"ILV-HARNESS-INSTALL (\{.*\})", text)
    info = json.loads(m.group(1)) if m else {"error": text[-1500:]}
    rec["check"] = info
    ok = (m is not None and f"bl_ext.user_default.{manifest['id']}" in info.get("addons", [])
          and "ILV_PREVIEW" in info.get("engines", []) and "tfar" in info.get("embreex", {})
          and not log_errors(text))
    check(report, "extension_enabled_engine_embreex", ok,
          {k: info.get(k) for k in ("addons", "embreex", "module_file")} | {"log_errors": log_errors(text)})
    rec["viewport_warmup_s"] = info.get("viewport_warmup_s")  # a figure: the first session's compile
    check(report, "extension_viewport_session", m is not None and info.get("viewport_warmup_s") is not None,
          {k: info.get(k) for k in ("viewport_warmup_s", "viewport_warmup_error")})
    j = info.get("jit", {})
    check(report, "extension_compiled_kernels", str(j.get("status", "")).startswith("compiled kernels: numba")
          and j.get("same") is True and "/extensions/" in str(j.get("numba_file", "")), j)


def build_blends(run, args, report):
    res = {}
    for name in args.scenes:
        rc, text, dt = run.blender(f"build_{name}", ["-b", "--python", f"{STAGE}/build_blend.py", "--", name,
                                                     f"{STAGE}/blend/{name}.blend", str(args.resolution[0]),
                                                     str(args.resolution[1]), f"{STAGE}/src"], 300)
        path = os.path.join(run.root, STAGE.lstrip("/"), "blend", name + ".blend")
        res[name] = {"rc": rc, "seconds": dt, "ok": rc == 0 and os.path.exists(path)}
        if not res[name]["ok"]:
            report["harness_errors"].append(f"building {name}.blend failed: {text[-1500:]}")
    report["blends"] = res
    return [n for n in args.scenes if res[n]["ok"]]


def start_xvfb(root, logdir):
    sock = os.path.join(root, "tmp/.X11-unix/X" + XDISPLAY[1:])
    if os.path.exists(sock):
        os.unlink(sock)
    lock = os.path.join(root, "tmp/.X" + XDISPLAY[1:] + "-lock")
    if os.path.exists(lock):
        os.unlink(lock)
    f = open(os.path.join(logdir, "xvfb.log"), "wb")
    p = subprocess.Popen(rootmod.chroot_cmd(root, ["Xvfb", XDISPLAY, "-screen", "0", f"{SCREEN[0]}x{SCREEN[1]}x24",
                                                   "-nolisten", "tcp"]),
                         stdout=f, stderr=subprocess.STDOUT, start_new_session=True)
    for _ in range(200):
        if os.path.exists(sock) or p.poll() is not None:
            break
        time.sleep(0.05)
    if not os.path.exists(sock):
        rootmod.kill_group(p)
        raise RuntimeError("Xvfb did not start: " + open(os.path.join(logdir, "xvfb.log")).read()[-800:])
    return p


# Compare with Cycles in the window on a copy of a scene's .blend: the file must stay unmodified
# (bpy.data.is_dirty is only meaningful with a window: a background Blender calls every file dirty).
COMPARE_CLEAN = r"""
import bpy, json, shutil, sys
src, dst = sys.argv[sys.argv.index("--") + 1:][:2]
state = {"step": 0, "out": {}}
def tick():
    win = bpy.context.window_manager.windows[0]
    step = state["step"]
    state["step"] += 1
    out = state["out"]
    try:
        if step == 0:
            shutil.copyfile(src, dst)
            with bpy.context.temp_override(window=win):
                bpy.ops.wm.open_mainfile(filepath=dst)
            return 1.0
        if step == 1:
            out["dirty_before"] = bpy.data.is_dirty
            out["images_before"] = sorted(i.name for i in bpy.data.images)
            out["scenes_before"] = sorted(s.name for s in bpy.data.scenes)
            with bpy.context.temp_override(window=win):
                out["result"] = sorted(bpy.ops.ilv_preview.compare_cycles("EXEC_DEFAULT", percentage=25))
            return 1.0
        out["dirty_after"] = bpy.data.is_dirty
        out["images_after"] = sorted(i.name for i in bpy.data.images)
        out["scenes_after"] = sorted(s.name for s in bpy.data.scenes)
        out["runtime_images"] = sorted(i.name for i in bpy.data.images if getattr(i, "is_runtime_data", False))
    except Exception as exc:
        out["error"] = f"{type(exc).__name__}: {exc}"
    print("ILV-HARNESS-COMPARE " + json.dumps(out), flush=True)
    bpy.ops.wm.quit_blender()
    return None
bpy.app.timers.register(tick, first_interval=3.0, persistent=True)
"""


def compare_clean(run, st, scene, report):
    """The Compare with Cycles operator in the window leaves the user's file unmodified (issue 19)."""
    with open(os.path.join(st, "compare_clean.py"), "w") as f:
        f.write(COMPARE_CLEAN)
    rc, text, _ = run.blender("compare_clean", ["-p", "0", "0", str(SCREEN[0]), str(SCREEN[1]), "--python",
                                                f"{STAGE}/compare_clean.py", "--", f"{STAGE}/blend/{scene}.blend",
                                                f"{STAGE}/out/compare_clean.blend"], 240, env={"DISPLAY": XDISPLAY})
    m = re.search(r"ILV-HARNESS-COMPARE (\{.*\})", text)
    info = json.loads(m.group(1)) if m else {"error": text[-1500:]}
    report["compare_clean"] = info
    made = sorted(set(info.get("images_after", [])) - set(info.get("images_before", [])))
    ok = (info.get("dirty_before") is False and info.get("result") == ["FINISHED"] and info.get("dirty_after") is False
          and made == ["ILV Compare: Cycles", "ILV Compare: ILV Preview", "ILV Compare: relMSE"]
          and info.get("runtime_images") == made and info.get("scenes_after") == info.get("scenes_before"))
    check(report, "compare_with_cycles_leaves_the_file_unmodified", ok, info)


def gui_runs(run, args, scenes, report):
    for name in scenes:
        out = f"{STAGE}/out/{name}"
        argv = ["-p", "0", "0", str(SCREEN[0]), str(SCREEN[1]), f"{STAGE}/blend/{name}.blend",
                "--python", f"{STAGE}/gui_script.py", "--", "--out", out, "--steps", str(args.steps),
                "--step-ms", str(args.step_ms), "--step-deg", str(args.step_deg),
                "--converge-s", str(args.converge_s), "--cycles-converge-s", str(args.cycles_converge_s),
                "--pixel-size", str(args.pixel_size), "--budget-ms", str(args.budget_ms)]
        if name in args.f12_scenes:
            argv += ["--f12", f"{out}/f12_window_"]
        edit = dict(e.split(":", 1) for e in args.edit_scenes.split(",") if ":" in e).get(name)
        if edit:
            argv += ["--edit-object", edit]
        if args.no_ilv_workaround:
            argv.append("--no-ilv-workaround")
        rc, text, dt = run.blender(f"gui_{name}", argv, args.gui_timeout, env={"DISPLAY": XDISPLAY})
        sc = report["scenes"].setdefault(name, {})
        sc["gui_run"] = {"rc": rc, "seconds": round(dt, 1), "log": f"logs/gui_{name}.log"}
        sc["gui_log_errors"] = log_errors(text)
    # screenshots: xwd -> png (kept) and ppm (for the checks, removed later)
    run.chroot("convert_screenshots", ["/bin/sh", "-c",
               f"for f in {STAGE}/out/*/*.xwd; do [ -e \"$f\" ] || continue; b=${{f%.xwd}}; "
               "convert \"xwd:$f\" \"$b.png\" && convert \"xwd:$f\" \"$b.ppm\" && rm -f \"$f\"; done"], 300)


def cli_renders(run, args, scenes, report):
    for name in scenes:
        rc, text, dt = run.blender(f"render_b_{name}", ["-b", f"{STAGE}/blend/{name}.blend", "-E", "ILV_PREVIEW",
                                                        "-o", f"{STAGE}/out/{name}/blender_b_", "-F", "OPEN_EXR",
                                                        "-f", "1"], args.render_timeout)
        sc = report["scenes"].setdefault(name, {})
        sc["blender_b"] = {"rc": rc, "seconds": round(dt, 1), "log_errors": log_errors(text),
                           "log": f"logs/render_b_{name}.log"}
        m = re.findall(r"Time: (\S+)", text)
        if m:
            sc["blender_b"]["blender_time"] = m[-1]


def host_headless(args, scenes, out, report, root):
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    for name in scenes:
        sc = report["scenes"].setdefault(name, {})
        d = os.path.join(out, name)
        blend = os.path.join(root, STAGE.lstrip("/"), "blend", name + ".blend")
        hb = sc["headless"] = {}
        final = sc.get("gui", {}).get("modes", {}).get("ilv", {}).get("final")
        if final and final.get("camera"):
            fj = os.path.join(d, "ilv_final.json")
            with open(fj, "w") as f:
                json.dump(final, f)
            still = final.get("still_frames")
            for seed in (0, 1):
                cmd = [args.python, os.path.join(HERE, "headless_view.py"), blend, fj,
                       os.path.join(d, f"replay_seed{seed}.npy"), "--seed", str(seed)]
                if isinstance(still, int) and still >= 0:
                    cmd += ["--steps", str(still)]
                if args.budget_ms > 0:
                    cmd += ["--budget-ms", str(args.budget_ms)]
                hb[f"replay_seed{seed}"] = _host(cmd, os.path.join(d, f"replay_seed{seed}.log"), 600, env)
        cmd = [args.python, "-m", "ilv_engine", "render", blend, "--method", "ilv", "--resolution",
               str(args.resolution[0]), str(args.resolution[1]), "--out", os.path.join(d, "cli_ilv.exr"),
               "--json", os.path.join(d, "cli_ilv.json")]
        hb["cli_render"] = _host(cmd, os.path.join(d, "cli_ilv.log"), args.render_timeout, env)


def _host(cmd, logpath, timeout, env):
    t0 = time.time()
    with open(logpath, "wb") as f:
        p = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=REPO, env=env, start_new_session=True)
        try:
            rc = p.wait(timeout)
        except subprocess.TimeoutExpired:
            rootmod.kill_group(p)
            rc = "timeout"
        except BaseException:
            rootmod.kill_group(p)
            raise
    log(f"host {os.path.basename(logpath)}: rc={rc} in {time.time() - t0:.1f} s")
    return {"rc": rc, "seconds": round(time.time() - t0, 1), "cmd": " ".join(cmd),
            "log": os.path.relpath(logpath, os.path.dirname(os.path.dirname(logpath)))}


# -- checks -------------------------------------------------------------------------------
def evaluate(report, scenes, out):
    import numpy as np  # noqa: PLC0415

    sys.path.insert(0, REPO)
    from ilv_engine.imageio import read_rgb  # noqa: PLC0415
    from ilv_engine.metrics import mean_radiance, relmse  # noqa: PLC0415

    for name in scenes:
        sc = report["scenes"][name]
        d = os.path.join(out, name)
        g = sc.get("gui") or {}
        modes = g.get("modes", {})
        pre = name + ":"
        # the window run itself
        check(report, pre + "gui_run", sc["gui_run"]["rc"] == 0 and bool(g) and not g.get("errors"),
              {"rc": sc["gui_run"]["rc"], "errors": g.get("errors", ["no gui.json"])[:5]})
        check(report, pre + "gui_log_clean", not sc["gui_log_errors"], sc["gui_log_errors"][:8])
        check(report, pre + "ilv_engine_defects", not g.get("engine_defects"), g.get("engine_defects", []))
        # screenshots not blank
        shots = {}
        for tag in sorted(g.get("screenshots", {})):
            ppm = os.path.join(d, tag + ".ppm")
            if not os.path.exists(ppm):
                shots[tag] = None
                continue
            img = read_ppm(ppm)
            mode = tag.rsplit("_", 1)[0]
            region = modes.get(mode, {}).get("region") or g.get("region")
            c = crop(img, region, g["window"]).astype(np.float32)
            shots[tag] = {"std": round(float(c.std()), 2), "mean": round(float(c.mean()), 2), "png": tag + ".png"}
        sc["screenshots"] = shots
        blank = [t for t, s in shots.items() if s is None or s["std"] <= TOL["blank_std"]]
        check(report, pre + "screenshots_not_blank", bool(shots) and not blank, {"blank_or_missing": blank})
        # rates while orbiting: ILV / Solid
        solids = [modes[m]["orbit"] for m in ("solid", "solid2") if modes.get(m, {}).get("orbit")]
        io_ = modes.get("ilv", {}).get("orbit")
        if solids and io_:
            so = {k: sum(o[k] for o in solids) / len(solids) for k in ("ui_timer_hz", "redraw_hz", "steps_per_s")}
            sc["solid_baseline"] = so | {"orbits": len(solids)}
            ratios = {"ui_timer_hz": io_["ui_timer_hz"] / max(so["ui_timer_hz"], 1e-9),
                      "redraw_hz": io_["redraw_hz"] / max(so["redraw_hz"], 1e-9),
                      "steps_per_s": io_["steps_per_s"] / max(so["steps_per_s"], 1e-9)}
            co = modes.get("cycles", {}).get("orbit")
            if co:
                ratios.update({"cycles_ui_timer_hz": co["ui_timer_hz"] / max(so["ui_timer_hz"], 1e-9),
                               "cycles_redraw_hz": co["redraw_hz"] / max(so["redraw_hz"], 1e-9)})
            sc["orbit_ratios_vs_solid"] = ratios
        if io_:
            # the gate: a hard floor on the ILV view's stalls (the ratios above are figures only)
            still = modes.get("ilv", {}).get("still") or {}
            stalls = {"orbit_ui_timer_max_gap_s": io_["ui_timer_max_gap_s"],
                      "orbit_redraw_max_gap_s": io_["redraw_max_gap_s"],
                      "converging_ui_timer_max_gap_s": still.get("ui_timer_max_gap_s", float("inf"))}
            solid_stall = max((max(o["ui_timer_max_gap_s"], o["redraw_max_gap_s"]) for o in solids), default=0.0)
            limit = max(TOL["ui_stall_s"], TOL["ui_stall_vs_solid"] * solid_stall)
            sc["ilv_stalls_s"] = stalls
            sc["ilv_stall_limit_s"] = {"limit_s": limit, "solid_longest_gap_s": solid_stall}
            detail = {k: round(v, 3) for k, v in stalls.items()}
            detail.update(limit_s=round(limit, 3), solid_longest_gap_s=round(solid_stall, 3),
                          ilv_images_shown=io_.get("ilv_images_shown"),
                          ratios_vs_solid_reported={k: round(v, 3)
                                                    for k, v in sc.get("orbit_ratios_vs_solid", {}).items()})
            check(report, pre + "ilv_orbit_responsive",
                  max(stalls.values()) <= limit and io_.get("ilv_images_shown", 0) > 0, detail)
        else:
            check(report, pre + "ilv_orbit_responsive", False, "orbit records missing")
        # a scene edit while the ILV view runs: the object moved and back, each an edit of that
        # object alone that keeps part of the cache (edits.py), each followed by a new image
        edit_obj = dict(e.split(":", 1) for e in report["args"]["edit_scenes"].split(",") if ":" in e).get(name)
        if edit_obj:
            ed = modes.get("ilv", {}).get("edit") or {}
            seen, steps = ed.get("edits", []), ed.get("steps", [])
            ok = (len(seen) >= 2 and len(steps) == 2
                  and all(st.get("seen") and st.get("image_after_s") is not None for st in steps)
                  and all(not e["full"] and e["objects"] == [edit_obj] and e["points_kept"] > 0 for e in seen[:2]))
            check(report, pre + "viewport_edit_keeps_cache", ok,
                  {"edits": [{k: e[k] for k in ("full", "objects", "points_kept", "points_dropped", "records_dropped")}
                             for e in seen[:2]],
                   "steps": steps})
        # a render setting changed in the window while the ILV view runs reaches the session and
        # gives a new image (settings are live), and so does setting it back
        sc_steps = (modes.get("ilv", {}).get("settings_change") or {}).get("steps", [])
        check(report, pre + "viewport_settings_live",
              len(sc_steps) == 2 and all(st.get("applied_s") is not None and st.get("image_after_s") is not None
                                         for st in sc_steps), {"steps": sc_steps})
        # converged viewport image vs headless replay of the same view
        final = modes.get("ilv", {}).get("final") or {}
        gui_npy = os.path.join(d, "ilv_converged.npy")
        r0, r1 = os.path.join(d, "replay_seed0.npy"), os.path.join(d, "replay_seed1.npy")
        if os.path.exists(gui_npy) and os.path.exists(r0) and os.path.exists(r1):
            a, b0, b1 = np.load(gui_npy), np.load(r0), np.load(r1)
            # compared as 4 x 4 block means: unconverged caustics (the sphere flakes) make per-pixel
            # relMSE a matter of a few fireflies, so that a per-pixel noise floor from one seed pair
            # was itself too noisy a yardstick (a run failed at 1.47 against a limit of 1.41)
            floor = relmse(_blocks(b1), _blocks(b0))
            e = relmse(_blocks(a), _blocks(b0))
            lim = max(TOL["view_relmse_factor"] * floor, TOL["view_relmse_min"])
            mr = mean_radiance(a) / max(mean_radiance(b0), 1e-12)
            # advisory (not a check): pixels that show the background (black) in both replays but
            # something in the converged viewport image: points left over from the orbit
            bg = (b0.max(-1) < 1e-4) & (b1.max(-1) < 1e-4)
            stale = bg & (a.max(-1) > 0.01)
            sc["viewport_vs_headless"] = {"relmse": e, "noise_floor_relmse": floor, "limit": lim,
                                          "mean_ratio": mr, "converged": final.get("idle"),
                                          "size": list(a.shape[:2]), "background_pixels": int(bg.sum()),
                                          "stale_background_pixels": int(stale.sum())}
            if stale.sum():
                report["advisories"].append(
                    f"{name}: {int(stale.sum())} of {int(bg.sum())} background pixels of the converged viewport "
                    "image are not black (points left over from the orbit; see ilv_converged.png)")
            sc["viewport_vs_headless"]["still_frames"] = final.get("still_frames")
            # a view that did not converge in the wait (the sphere flakes' caustics) still carries
            # its orbit's history, which the replay does not have: there only the mean must agree
            converged = bool(final.get("idle"))
            check(report, pre + "viewport_matches_headless",
                  (e <= lim or not converged) and abs(mr - 1) <= TOL["view_mean_rel"],
                  {"relmse": round(e, 5), "limit": round(lim, 5), "mean_ratio": round(mr, 4),
                   "converged": final.get("idle"), "still_frames": final.get("still_frames")})
            # the screen shows that image (colour management: Standard view transform = sRGB)
            ppm = os.path.join(d, "ilv_converged.ppm")
            if os.path.exists(ppm):
                reg = final["region"]
                c = crop(read_ppm(ppm), reg, g["window"]).astype(np.float64)
                h, w = a.shape[:2]
                ys = ((np.arange(h) + 0.5) * reg["height"] / h).astype(int)
                xs = ((np.arange(w) + 0.5) * reg["width"] / w).astype(int)
                mad = float(np.mean(np.abs(c[ys][:, xs] - srgb8(a))))
                sc["screen_vs_engine_image"] = {"mad_8bit": mad}
                check(report, pre + "screen_shows_engine_image", mad <= TOL["screen_mad_8bit"],
                      {"mad_8bit": round(mad, 3)})
        else:
            check(report, pre + "viewport_matches_headless", False,
                  {"missing": [p for p in (gui_npy, r0, r1) if not os.path.exists(p)]})
        # F12: blender -b and the window's F12 vs the command line
        cli = os.path.join(d, "cli_ilv.exr")
        cands = {"blender_b": sorted(glob.glob(os.path.join(d, "blender_b_*.exr"))),
                 "f12_window": sorted(glob.glob(os.path.join(d, "f12_window_*.exr")))}
        for key, files in cands.items():
            if key == "f12_window" and name not in report["args"]["f12_scenes"]:
                continue
            if not files or not os.path.exists(cli):
                check(report, f"{pre}{key}_matches_cli", False, {"missing": key if not files else "cli_ilv.exr"})
                continue
            img, ref = read_rgb(files[-1]), read_rgb(cli)
            if img.shape != ref.shape:
                check(report, f"{pre}{key}_matches_cli", False, {"shapes": [img.shape, ref.shape]})
                continue
            e = relmse(img, ref)
            mr = mean_radiance(img) / max(mean_radiance(ref), 1e-12)
            sc[f"{key}_vs_cli"] = {"relmse": e, "mean_ratio": mr, "image": os.path.basename(files[-1])}
            log_ok = not sc.get("blender_b", {}).get("log_errors") if key == "blender_b" else True
            check(report, f"{pre}{key}_matches_cli", e <= TOL["f12_relmse"] and abs(mr - 1) <= TOL["f12_mean_rel"]
                  and log_ok, {"relmse": round(e, 6), "mean_ratio": round(mr, 4),
                               "log_errors": sc.get("blender_b", {}).get("log_errors", [])[:3]
                               if key == "blender_b" else []})


def summary(report):
    lines = ["", f"GUI harness: {report['passed']}/{report['total']} checks passed in {report['seconds']:.0f} s "
             f"(root {report['root_seconds']:.0f} s)"]
    for name, sc in report["scenes"].items():
        g = (sc.get("gui") or {}).get("modes", {})
        row = [name]
        for mode in ("solid", "ilv", "cycles", "solid2"):
            o = g.get(mode, {}).get("orbit")
            if o:
                extra = f" draw {o['view_draw_ms_mean']:.1f} ms, {o.get('ilv_images_per_s', 0):.1f} img/s" \
                    if "view_draw_ms_mean" in o else ""
                row.append(f"{mode}: {o['redraw_hz']:.1f} redraw/s, ui {o['ui_timer_hz']:.1f} Hz{extra}")
        lines.append("  " + " | ".join(row))
        r = sc.get("orbit_ratios_vs_solid")
        if r:
            lines.append(f"    ILV/Solid: ui {r['ui_timer_hz']:.2f}, redraw {r['redraw_hz']:.2f}"
                         + (f"; Cycles/Solid: ui {r['cycles_ui_timer_hz']:.2f}, redraw {r['cycles_redraw_hz']:.2f}"
                            if "cycles_ui_timer_hz" in r else "") + " (figures)")
        s = sc.get("ilv_stalls_s")
        if s:
            lim = sc["ilv_stall_limit_s"]
            gaps = ", ".join(f"{k[:-2].replace('_', ' ')} {v:.2f} s" for k, v in s.items())
            lines.append(f"    ILV longest stall: {gaps} (limit {lim['limit_s']:.2f} s; "
                         f"Solid's longest {lim['solid_longest_gap_s']:.2f} s)")
        v = sc.get("viewport_vs_headless")
        if v:
            lines.append(f"    viewport vs headless: relMSE {v['relmse']:.4f} (noise floor {v['noise_floor_relmse']:.4f},"
                         f" limit {v['limit']:.4f}), mean ratio {v['mean_ratio']:.3f}, converged {v['converged']}")
        for key in ("blender_b", "f12_window"):
            v = sc.get(f"{key}_vs_cli")
            if v:
                lines.append(f"    {key} vs CLI: relMSE {v['relmse']:.5f}, mean ratio {v['mean_ratio']:.4f}")
    failed = [k for k, c in report["checks"].items() if not c["ok"]]
    if failed:
        lines.append("FAILED: " + ", ".join(failed))
    for a in report["advisories"]:
        lines.append("ADVISORY: " + a)
    for e in report["harness_errors"]:
        lines.append("HARNESS ERROR: " + e[:500])
    return "\n".join(lines)


def _guarded(report, fn, *a):
    try:
        fn(*a)
    except Exception:  # recorded; the checks then report the missing files
        import traceback  # noqa: PLC0415

        report["harness_errors"].append(traceback.format_exc())


def collect(st, out, scenes, report):
    """Copy the results out of the root and load each scene's gui.json."""
    src = os.path.join(st, "out")
    for name in scenes:
        d = os.path.join(out, name)
        if os.path.isdir(os.path.join(src, name)):
            shutil.copytree(os.path.join(src, name), d, dirs_exist_ok=True)
        os.makedirs(d, exist_ok=True)
        gj = os.path.join(d, "gui.json")
        report["scenes"].setdefault(name, {})["gui"] = json.load(open(gj)) if os.path.exists(gj) else None


def _blocks(img, k=None):
    """Mean over k x k pixel blocks (k = TOL["view_block_px"]; the image cropped to a multiple of k)."""
    k = k or TOL["view_block_px"]
    h, w = (img.shape[0] // k) * k, (img.shape[1] // k) * k
    return img[:h, :w].reshape(h // k, k, w // k, k, -1).mean(axis=(1, 3))


def main():
    args = parse_args()
    t_start = time.time()
    out = os.path.abspath(args.out)
    if os.path.exists(out):
        shutil.rmtree(out)
    logdir = os.path.join(out, "logs")
    os.makedirs(logdir)
    with open(os.path.join(REPO, "blender_manifest.toml"), "rb") as f:
        manifest = tomllib.load(f)
    if args.zip:
        zips = {PLATFORM: os.path.abspath(args.zip)}
    else:
        zips = {p: os.path.join(REPO, "dist", zip_name(manifest, p)) for p in manifest["platforms"]}
    report = {"args": vars(args), "tolerances": TOL, "checks": {}, "scenes": {}, "harness_errors": [],
              "advisories": [],
              "manifest": {k: manifest.get(k) for k in ("id", "version", "tagline", "blender_version_min",
                                                         "platforms", "permissions")}}
    if not args.zip and (args.build or not all(os.path.exists(z) for z in zips.values())):
        subprocess.run([sys.executable, os.path.join(REPO, "tools", "build_extension.py"), "--out-dir",
                        os.path.join(REPO, "dist")], check=True, timeout=900)
    report["extension"] = {"zips": {p: os.path.basename(z) for p, z in zips.items()}}
    t = time.time()
    root = rootmod.prepare(args.root)
    report["root"] = root
    report["root_seconds"] = time.time() - t
    st = stage(root, zips, args)
    run = Runner(root, logdir)
    xvfb = None
    status = 2
    try:
        with rootmod.mounted(root):
            validate(run, zips, report)
            install(run, st, os.path.basename(zips[PLATFORM]), manifest, report)
            scenes = build_blends(run, args, report)
            t = time.time()
            xvfb = start_xvfb(root, logdir)
            try:
                gui_runs(run, args, scenes, report)
                if scenes:
                    compare_clean(run, st, scenes[0], report)
            finally:
                rootmod.kill_group(xvfb)
            report["gui_seconds"] = time.time() - t
            collect(st, out, scenes, report)
            # the host's headless renders (not timed against anything) overlap Blender's -b renders
            t = time.time()
            host = threading.Thread(target=_guarded, args=(report, host_headless, args, scenes, out, report, root),
                                    daemon=True)
            host.start()
            try:
                cli_renders(run, args, scenes, report)
                report["blender_b_seconds"] = time.time() - t
            finally:
                host.join()
            report["headless_seconds"] = time.time() - t
            collect(st, out, scenes, report)
        evaluate(report, scenes, out)
        for ppm in glob.glob(os.path.join(out, "*", "*.ppm")):
            os.unlink(ppm)
        status = 0 if all(c["ok"] for c in report["checks"].values()) else 1
    except Exception as exc:  # the harness itself failed: still write what we have
        import traceback  # noqa: PLC0415

        report["harness_errors"].append(traceback.format_exc())
        log(f"harness failed: {exc}")
    finally:
        rootmod.unmount_all(root)
    report["subprocesses"] = run.records
    report["seconds"] = time.time() - t_start
    report["passed"] = sum(c["ok"] for c in report["checks"].values())
    report["total"] = len(report["checks"])
    report["status"] = status
    with open(os.path.join(out, "report.json"), "w") as f:
        json.dump(report, f, indent=2, default=str)
    print(summary(report))
    print(f"report: {os.path.join(out, 'report.json')}")
    return status


if __name__ == "__main__":
    sys.exit(main())
