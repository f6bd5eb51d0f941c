"""What tests that drive the engine share: fast settings, F12 through Blender's operator, and a stand-in
RenderEngine that records what ``final_render.render_final`` asks of Blender."""
import time

import numpy as np

from ilv_engine.blender.compat import set_multilayer_exr


def fast_settings(scene, m=4, n=8, samples=4):
    p = scene.ilv_preview
    p.gather_m, p.gather_n, p.pixel_samples, p.light_samples = m, n, samples, 2
    return scene


def render_with_engine(bpy, scene, path, multilayer=False):
    scene.render.engine = "ILV_PREVIEW"
    scene.render.filepath = str(path)
    scene.render.use_file_extension = False
    if multilayer:
        set_multilayer_exr(scene.render.image_settings)
    else:
        scene.render.image_settings.file_format = "OPEN_EXR"
        scene.render.image_settings.color_depth = "32"
        scene.render.image_settings.exr_codec = "ZIP"
    bpy.ops.render.render(write_still=True)
    return path


class _Pass:
    def __init__(self, name, channels, n):
        self.name = name
        self.rect = np.zeros((n, channels), np.float32)


class _Layer:
    def __init__(self, n, names):
        self.passes = _Passes([_Pass("Combined", 4, n)] + [_Pass(p, 3, n) for p in names])


class _Passes(list):
    def __getitem__(self, key):
        if isinstance(key, str):
            return next(p for p in self if p.name == key)
        return list.__getitem__(self, key)


class _Result:
    def __init__(self, w, h, names):
        self.layers = [_Layer(w * h, names)]


class StandInEngine:
    """The RenderEngine methods render_final uses, recorded (RenderEngine cannot be instantiated)."""

    def __init__(self, cancel_after=None):
        self.cancel_after = cancel_after
        self.t0 = time.perf_counter()
        self.cancel_seen_at = None
        self.progress, self.stats, self.reports, self.results = [], [], [], []
        self.added = []

    def test_break(self):
        if self.cancel_after is not None and time.perf_counter() - self.t0 > self.cancel_after:
            self.cancel_seen_at = self.cancel_seen_at or time.perf_counter()
            return True
        return False

    def update_progress(self, value):
        self.progress.append(value)

    def update_stats(self, a, b):
        self.stats.append(b)

    def report(self, level, message):
        self.reports.append((set(level), message))

    def add_pass(self, name, channels, chan_id, layer=""):
        self.added.append(name)

    def begin_result(self, x, y, w, h):
        r = _Result(w, h, self.added)
        self.results.append(r)
        return r

    def end_result(self, result):
        pass


class StandInViewportEngine:
    """What ViewportController.view_draw / view_update ask of the RenderEngine, recorded."""

    def __init__(self):
        self.status, self.reports = [], []

    def update_stats(self, _a, text):
        self.status.append(text)

    def report(self, level, message):
        self.reports.append((set(level), message))

    def bind_display_space_shader(self, _scene):
        pass

    def unbind_display_space_shader(self):
        pass


class StandInTexture:
    """The viewport's GPU texture, stood in for (headless: no window to draw in)."""

    def update(self, image, version):
        self.image = image

    def draw(self, *_args):
        pass

    def free(self):
        pass


class StandInOperator:
    """``self`` for ``ILVPREVIEW_OT_compare_cycles.execute`` called directly (as another add-on's
    script may): its properties, and the reports it makes, recorded."""

    use_denoising = False

    def __init__(self, samples=4, percentage=25):
        self.samples, self.percentage = samples, percentage
        self.reports = []

    def report(self, level, message):
        self.reports.append((set(level), message))


def finite_number(v):
    """Whether ``v`` is an int or float (not a bool) and finite."""
    import math  # noqa: PLC0415

    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def non_finite_paths(v, path=""):
    """Paths ("/key/0/...") of the floats under ``v`` (dicts and lists) that are not finite (NaN, Inf)."""
    import math  # noqa: PLC0415

    if isinstance(v, dict):
        return [p for k, x in v.items() for p in non_finite_paths(x, f"{path}/{k}")]
    if isinstance(v, list):
        return [p for i, x in enumerate(v) for p in non_finite_paths(x, f"{path}/{i}")]
    return [path] if isinstance(v, float) and not math.isfinite(v) else []


def run_bench(tmp_path_factory, label, argv):
    """``benchmarks.bench.main(argv + ["--out", ...])`` with a fresh reference cache of its own (the run
    renders its references), the factory settings read after it: (exit code, seconds, out folder, bench.json)."""
    import json  # noqa: PLC0415

    import bpy  # noqa: PLC0415

    from benchmarks.bench import main  # noqa: PLC0415
    from ilv_engine.blender import reference  # noqa: PLC0415

    tmp = tmp_path_factory.mktemp(label)
    saved = reference.CACHE
    reference.CACHE = str(tmp / "references")
    (tmp / "references").mkdir()
    try:
        t0 = time.perf_counter()
        rc = main(list(argv) + ["--out", str(tmp / "out")])
        seconds = time.perf_counter() - t0
    finally:
        reference.CACHE = saved
        bpy.ops.wm.read_factory_settings(use_empty=True)
    return rc, seconds, tmp / "out", json.loads((tmp / "out" / "bench.json").read_text())
