"""What the bench's parts share: scene loading, Cycles renders and references, errors, memory, a log."""
from __future__ import annotations

import hashlib
import os
import resource
import sys
import time

import numpy as np

from ilv_engine.blender.scenes import SceneError, load_scene, scene_path

# The repository root: ``out/bench`` by default, the scaling children run there, ``sample_scenes`` is in it.
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

class Log:
    """Progress lines on stderr, with the seconds since the bench started."""

    def __init__(self):
        self.t0 = time.perf_counter()

    def __call__(self, msg):
        print(f"[bench {time.perf_counter() - self.t0:7.1f} s] {msg}", file=sys.stderr, flush=True)


def bpy_module():
    import bpy  # noqa: PLC0415

    return bpy


def load(spec, resolution):
    """Open scene ``spec`` (a sample-scene name, a ``.blend`` or a builder ``.py``) at ``resolution``: a side N
    (N x N) or (W, H); the ``bpy`` scene."""
    size = (resolution, resolution) if np.isscalar(resolution) else tuple(resolution)
    return load_scene(spec, size)


def check_scenes(specs):
    """Refuse (SystemExit, one line per scene) the ``--scenes`` entries that name no scene: every part takes a
    sample-scene name (``stress_*`` included), a ``.blend`` or a builder ``.py``, as ``render`` does."""
    bad = []
    for spec in specs:
        try:
            scene_path(spec)
        except SceneError as exc:
            bad.append(str(exc))
    if bad:
        raise SystemExit("unknown scene(s): " + "; ".join(bad))


def export():
    """The SceneModel of the open scene (its camera required)."""
    from ilv_engine.blender.export import export_scene  # noqa: PLC0415

    model = export_scene(bpy_module().context.evaluated_depsgraph_get())
    if model.camera is None:
        raise SystemExit("the scene has no camera")
    return model


def errors(img, ref):
    """relMSE (eps 0.01), mean ratio and HDR-FLIP (None without flip-evaluator): ``cli.errors``' figures."""
    from ilv_engine.cli import errors as cli_errors  # noqa: PLC0415

    e = cli_errors(img, ref)
    return {"relmse": e["relmse"], "relmse_eps": e["relmse_eps"], "mean_ratio": e["mean_ratio"],
            "flip": e.get("flip")}


class Memory:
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


def median(xs):
    return float(np.median(xs)) if len(xs) else None


def mean(xs):
    xs = [x for x in xs if x is not None]
    return float(np.mean(xs)) if xs else None


def set_camera(scene, camera):
    """Point the bpy scene's camera at ``camera`` (a scene.Camera): its view, and its magnification
    (a zoom, ``camera.zoom_cameras``: the lens, or the orthographic scale, scaled to the projection's
    x scale; the scene camera's shift and sensor stay)."""
    from mathutils import Matrix  # noqa: PLC0415

    bpy = bpy_module()
    cam = scene.camera
    m = np.linalg.inv(camera.view_matrix)
    scale = cam.matrix_world.to_scale()
    cam.matrix_world = Matrix(m.tolist()) @ Matrix.Diagonal((scale[0], scale[1], scale[2], 1.0))
    render = scene.render
    depsgraph = bpy.context.evaluated_depsgraph_get()
    now = np.array(cam.calc_matrix_camera(depsgraph, x=int(camera.width), y=int(camera.height),
                                          scale_x=render.pixel_aspect_x, scale_y=render.pixel_aspect_y))
    zoom = float(camera.projection_matrix[0, 0]) / float(now[0, 0])
    if abs(zoom - 1.0) > 1e-6:
        if cam.data.type == "ORTHO":
            cam.data.ortho_scale /= zoom
        else:
            cam.data.lens *= zoom
    bpy.context.view_layer.update()


def cycles(scene, tmp, samples, denoise=False, seed=0):
    """One Cycles render of the bpy scene as it is; (image, seconds of the whole operator call)."""
    from ilv_engine.blender.reference import render_cycles  # noqa: PLC0415
    from ilv_engine.imageio import read_rgb  # noqa: PLC0415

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
        scene = load("cornell_box_1", 32)
        img, _ = cycles(scene, tmp, 1, False, 1)
        dimg, _ = cycles(scene, tmp, 1, True, 1)
        out["denoiser"] = scene.cycles.denoiser
        out["max_abs_change"] = float(np.max(np.abs(dimg - img)))
        out["available"] = out["max_abs_change"] > 1e-6
    except Exception as e:  # noqa: BLE001  (a wheel without OIDN: record it, keep going without)
        out.update(available=False, error=repr(e))
    return out


def view_reference(spec, scene, camera, samples, tmp):
    """Cycles reference of one orbit view of scene ``spec`` (a sample name, .blend or builder), cached
    beside the F12 references (``reference.cached_render``: re-rendered when the scene's file changed)."""
    from ilv_engine.blender import reference  # noqa: PLC0415

    view = hashlib.sha1(np.round(np.asarray(camera.view_matrix, np.float64), 6).tobytes()
                        + np.round(np.asarray(camera.projection_matrix, np.float64), 6).tobytes()).hexdigest()[:12]
    key = reference.reference_key(spec, camera.width, camera.height, samples, 0, view=view)

    def render(path):
        set_camera(scene, camera)
        return reference.render_cycles(scene, path, samples=samples, seed=0)

    img, stats = reference.cached_render(key, reference.scene_digest(spec), render)
    return img, {"samples": samples, "seconds": stats.get("seconds"), "cached": stats["cached"], "key": key}


def reference_frames(frames, every):
    """The orbit frames compared with a Cycles view reference: every ``every``-th frame and the last."""
    return sorted(set(range(0, frames, max(1, every))) | {frames - 1})
