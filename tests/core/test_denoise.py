"""OpenImageDenoise through ctypes (denoise.py): found beside Blender, denoises, says why not; the aux images;
the viewport worker's still-view denoise (worker.py), driven with a fake session as test_viewport_worker does."""
import importlib.util
import os
import sys
import threading
import time
import types

import numpy as np
import pytest

from core_util import quad, wait
from ilv_engine import denoise, worker as worker_module
from ilv_engine.camera import orbit_cameras
from ilv_engine.integrator import RenderContext
from ilv_engine.scene import Camera, SceneModel
from ilv_engine.session import FrameResult
from ilv_engine.settings import RenderSettings
from ilv_engine.worker import ViewportWorker, stats_line

HAS_BPY = importlib.util.find_spec("bpy") is not None  # the bpy wheel ships libOpenImageDenoise


def real_denoiser():
    if not HAS_BPY:
        pytest.skip("no bpy wheel installed here: Blender's OpenImageDenoise is not on this machine")
    d = denoise.get_denoiser()
    assert d.available, d.message  # the bpy wheel is installed: its library must load
    return d


def red_wall():
    """A diffuse red wall (specular 0: its albedo is the base colour) before a grey world, and a camera facing it."""
    sc = SceneModel()
    red = sc.materials.add("red", base_color=(0.8, 0.1, 0.1), specular=0.0)
    sc.add_mesh(quad((0, 1, 1), (0.5, 0, 0), (0, 0, 0.5)), red, name="Wall")
    sc.world = np.float32([0.25, 0.5, 2.0])  # the blue channel beyond 1: clamped in the albedo
    return sc, Camera.look_at((0.0, -1.0, 1.0), (0.0, 1.0, 1.0), fov_deg=60, width=24, height=20)


# -- the library ------------------------------------------------------------------------------
def test_real_denoise_of_a_noisy_constant_image_lowers_its_error_a_lot():
    d = real_denoiser()
    rng = np.random.default_rng(3)
    truth = np.full((64, 80, 3), 0.5, np.float32)
    noisy = truth * rng.exponential(1.0, (64, 80, 1)).astype(np.float32)  # 1-sample-like noise, mean kept
    albedo = np.full_like(truth, 0.8)
    normal = np.zeros_like(truth)
    normal[..., 2] = 1
    before = np.mean((noisy - truth) ** 2)
    for out in (d.denoise(noisy, albedo, normal), d.denoise(noisy, quality="fast")):
        assert out.shape == truth.shape and out.dtype == np.float32 and np.isfinite(out).all()
        assert np.mean((out - truth) ** 2) < 0.05 * before
    # NaN and inf are cleaned before OIDN sees them: the output stays finite and near the truth
    noisy[3, 4] = np.nan
    noisy[5, 6] = np.inf
    out = d.denoise(noisy.astype(np.float64), albedo, normal)  # (any float input is made float32)
    assert np.isfinite(out).all() and np.mean((out - truth) ** 2) < 0.05 * before
    with pytest.raises(ValueError):
        d.denoise(noisy[..., :2])
    with pytest.raises(ValueError):
        d.denoise(noisy, albedo[:10])
    with pytest.raises(ValueError):
        d.denoise(noisy, quality="best")


def test_a_missing_library_says_why_and_denoise_raises(monkeypatch, tmp_path):
    monkeypatch.setenv(denoise.ENV_VAR, str(tmp_path / "nothing.so"))
    assert denoise.find_library() is None
    d = denoise.Denoiser()
    assert d.available is False and denoise.ENV_VAR in d.message and "nothing.so" in d.message
    with pytest.raises(denoise.DenoiseError, match="not available"):
        d.denoise(np.zeros((4, 4, 3), np.float32))
    monkeypatch.delenv(denoise.ENV_VAR)
    d = denoise.Denoiser(finder=lambda: None)  # the search found nothing
    assert not d.available and "OpenImageDenoise not available" in d.message
    bogus = tmp_path / "libOpenImageDenoise.so.2"
    bogus.write_bytes(b"not a library")
    d = denoise.Denoiser(path=str(bogus))
    assert not d.available and "could not be loaded" in d.message


@pytest.mark.parametrize("platform, name, layout", [
    ("linux", "libOpenImageDenoise.so.2", "lib"),                     # a Linux release / the bpy wheel
    ("darwin", "libOpenImageDenoise.2.dylib", "Resources/lib"),      # Blender.app/Contents/Resources/lib
    ("win32", "OpenImageDenoise.dll", "blender.shared"),              # a Windows release
])
def test_find_library_looks_beside_the_running_blender(monkeypatch, tmp_path, platform, name, layout):
    monkeypatch.delenv(denoise.ENV_VAR, raising=False)
    monkeypatch.setattr(denoise, "_platform", lambda: platform)
    root = tmp_path / ("Contents" if platform == "darwin" else "blender")
    (root / layout).mkdir(parents=True)
    (root / layout / name).write_bytes(b"")
    # the Python package of a running Blender: <root>/<version>/scripts/modules/bpy
    package = root / "5.0" / "scripts" / "modules" / "bpy"
    if platform == "darwin":  # Blender.app/Contents/Resources/5.0/...: Resources holds lib/
        package = root / "Resources" / "5.0" / "scripts" / "modules" / "bpy"
    fake = types.SimpleNamespace(__file__=str(package / "__init__.py"), app=types.SimpleNamespace(binary_path=""))
    monkeypatch.setitem(sys.modules, "bpy", fake)
    assert denoise.find_library() == os.path.normpath(str(root / layout / name))
    # the Blender binary's folder serves as well (bpy.app.binary_path), e.g. Contents/MacOS/Blender
    fake.__file__ = None
    binary = root / ("MacOS" if platform == "darwin" else ".") / "blender"
    fake.app.binary_path = str(binary)
    assert denoise.find_library() == os.path.normpath(str(root / layout / name))
    # the environment variable wins when it names a file
    other = tmp_path / "mine.so"
    other.write_bytes(b"")
    monkeypatch.setenv(denoise.ENV_VAR, str(other))
    assert denoise.find_library() == str(other)


# -- the auxiliary images ---------------------------------------------------------------------
def test_first_hit_aux_of_a_red_wall_and_the_world():
    sc, camera = red_wall()
    ctx = RenderContext.build(sc)
    albedo, normal = denoise.first_hit_aux(ctx, camera)
    assert albedo.shape == normal.shape == (20, 24, 3) and albedo.dtype == normal.dtype == np.float32
    centre = albedo[10, 12]
    np.testing.assert_allclose(centre, (0.8, 0.1, 0.1), atol=1e-5)  # a diffuse red wall: its base colour
    n = normal[10, 12]
    np.testing.assert_allclose(n, (0, -1, 0), atol=1e-5)  # facing the camera (which looks along +Y)
    # the corners miss the wall: the world's radiance clamped to [0, 1], normal 0 (as Cycles writes them)
    np.testing.assert_allclose(albedo[0, 0], (0.25, 0.5, 1.0), atol=1e-6)
    assert np.all(normal[0, 0] == 0)
    # several filter-drawn rays a pixel average: the wall's inside is unchanged, its edge is a blend
    a4, n4 = denoise.first_hit_aux(ctx, camera, samples=8)
    np.testing.assert_allclose(a4[10, 12], centre, atol=1e-5)
    wall = np.all(np.isclose(albedo, (0.8, 0.1, 0.1), atol=1e-5), axis=-1)
    assert wall.sum() > 20 and (~wall).sum() > 20
    edge = ~np.all(np.isclose(a4, (0.8, 0.1, 0.1), atol=1e-3) | np.isclose(a4, (0.25, 0.5, 1.0), atol=1e-3), axis=-1)
    assert edge.any()  # pixels across the wall's outline mix wall and world


def test_first_hit_aux_of_delta_glossy_and_emissive_surfaces():
    sc = SceneModel()
    mirror = sc.materials.add("mirror", base_color=(0.2, 0.3, 0.4), metallic=1.0, roughness=0.0)
    gold = sc.materials.add("gold", base_color=(0.9, 0.6, 0.2), metallic=1.0, roughness=0.4)
    lamp = sc.materials.add("lamp", base_color=(0.1, 0.1, 0.1), emission=(5.0, 0.2, 0.0), specular=0.0)
    sc.add_mesh(quad((-0.6, 1, 1), (0.3, 0, 0), (0, 0, 0.5)), mirror)
    sc.add_mesh(quad((0.0, 1, 1), (0.3, 0, 0), (0, 0, 0.5)), gold)
    sc.add_mesh(quad((0.6, 1, 1), (0.3, 0, 0), (0, 0, 0.5)), lamp)
    camera = Camera.look_at((0.0, -1.0, 1.0), (0.0, 1.0, 1.0), fov_deg=45, width=30, height=10)
    albedo, _ = denoise.first_hit_aux(RenderContext.build(sc), camera)
    assert np.all(albedo[5, 4] == 1.0)  # a perfect mirror: 1, as OIDN recommends for perfect specular
    np.testing.assert_allclose(albedo[5, 15], (0.9, 0.6, 0.2), atol=1e-5)  # a metal: its F0 tint
    np.testing.assert_allclose(albedo[5, 26], (1.0, 0.3, 0.1), atol=1e-5)  # emission adds, clamped to 1
    assert albedo.min() >= 0 and albedo.max() <= 1


def test_denoise_view_and_denoise_render():
    d = real_denoiser()
    sc, camera = red_wall()
    ctx = RenderContext.build(sc)
    rng = np.random.default_rng(5)
    albedo, _ = denoise.first_hit_aux(ctx, camera)
    truth = 0.6 * albedo
    noisy = (truth * rng.exponential(1.0, truth.shape[:2] + (1,))).astype(np.float32)
    out, aux = denoise.denoise_view(ctx, camera, noisy, d)
    assert np.mean((out - truth) ** 2) < 0.2 * np.mean((noisy - truth) ** 2)
    again, aux2 = denoise.denoise_view(ctx, camera, noisy, d, aux=aux)
    assert aux2 is aux  # reused, not traced again
    combined, passes, problem = denoise.denoise_render(ctx, camera, RenderSettings(pixel_samples=4), noisy, d)
    assert problem is None and set(passes) == {denoise.NOISY_PASS, denoise.ALBEDO_PASS, denoise.NORMAL_PASS}
    assert passes[denoise.NOISY_PASS] is noisy and not np.allclose(combined, noisy)
    # a cancelled render: nothing denoised; a missing library: the image as it was, and why
    assert denoise.denoise_render(ctx, camera, RenderSettings(), noisy, d, cancel=lambda: True) == (noisy, {}, None)
    missing = denoise.Denoiser(finder=lambda: None)
    combined, passes, problem = denoise.denoise_render(ctx, camera, RenderSettings(), noisy, missing)
    assert combined is noisy and passes == {} and "not available" in problem
    with pytest.raises(denoise.DenoiseError):
        denoise.denoise_view(ctx, camera, noisy, missing)


# -- the viewport worker ----------------------------------------------------------------------
class FakeSession:
    """What the worker asks of a ViewportSession: settings, ctx, step (a constant image, quickly)."""

    def __init__(self, scene, denoise_on=True):
        self.settings = RenderSettings(denoise=denoise_on)
        self.ctx = RenderContext.build(scene)
        self.stepped = []
        self.on_step = None  # called with each camera stepped (a test moves the view from here)

    def step(self, camera, **_options):
        time.sleep(0.002)
        self.stepped.append(camera)
        if self.on_step is not None:
            self.on_step(camera)
        return FrameResult(np.full((camera.height, camera.width, 3), 0.5, np.float32), {"ms": 2.0})

    def configure(self, *args):
        return False

    def close(self):
        pass


class FakeDenoiser:
    """Records each denoise; answers with a constant 7 (or raises, or is missing)."""

    def __init__(self, available=True, fail=False):
        self.available, self.fail = available, fail
        self.message = None if available else "OpenImageDenoise not available: a test says so"
        self.calls = []
        self.session = None  # with one: ``seen`` records the frames stepped at each call
        self.seen = []
        self.lock = threading.Lock()

    def denoise(self, color, albedo=None, normal=None, quality="balanced"):
        with self.lock:
            self.calls.append(time.perf_counter())
            if self.session is not None:
                self.seen.append(list(self.session.stepped))
        assert albedo.shape == normal.shape == color.shape  # the first hit's aux came along
        if self.fail:
            raise denoise.DenoiseError("OpenImageDenoise failed denoising: a test says so")
        return np.full_like(color, 7.0)


def _worker(denoiser, denoise_on=True):
    sc, camera = red_wall()
    session = FakeSession(sc, denoise_on)
    return ViewportWorker(lambda scene: session, denoiser=denoiser), session, sc, camera


def test_worker_denoises_a_still_view_and_not_a_moving_one():
    fake = FakeDenoiser()
    w, session, sc, camera = _worker(fake)
    fake.session = session
    try:
        cams = orbit_cameras(camera, sc, 40, 20.0)
        path = iter(cams[1:])

        def move(_camera):  # each frame posts the next camera of the orbit before it ends: a moving view
            nxt = next(path, None)
            if nxt is not None:
                w.post(camera=nxt)
            else:
                session.on_step = None

        session.on_step = move
        w.post(camera=cams[0], scene=sc, fraction=0.5)
        # the orbit ends and the camera stays: a denoised version comes, and the stats line says so
        assert wait(lambda: w.latest()[2].get("denoised"))  # (60 s: a fresh-clone CI run failed one of this test's waits)
        image, version, stats = w.latest()
        assert np.all(image == 7.0) and "Denoised" in stats_line(stats)
        first = fake.seen[0]
        assert first[:40] == cams  # no denoise while the camera moved: the first came after the orbit
        assert len(first) - 39 >= worker_module.DENOISE_START_FRAMES  # ... and after the view stayed
        assert all(c is cams[-1] for c in first[39:])
        # refinement goes on: the denoised image stays on screen; further denoises at most once a second
        time.sleep(2.5)
        assert np.all(w.latest()[0] == 7.0) and len(fake.calls) >= 2
        gaps = np.diff(fake.calls)
        assert gaps.min() >= 0.9 * worker_module.DENOISE_INTERVAL_S
        # the camera moves again: the undenoised frames show at once. It keeps moving (each frame posts
        # the other of two views): a view still again for DENOISE_START_FRAMES 2 ms frames would be
        # denoised before a 10 ms poll saw its undenoised frames (a fresh-clone CI run under load).
        back = iter([cams[1], cams[0]] * 1000)
        session.on_step = lambda _camera: w.post(camera=next(back, cams[0]))
        w.post(camera=cams[0])
        assert wait(lambda: np.all(w.latest()[0] == 0.5) and not w.latest()[2].get("denoised"))
        session.on_step = None
        assert w.messages == [] and w.error is None
    finally:
        w.stop()


def test_worker_without_a_library_or_with_a_failing_denoise_goes_on_undenoised():
    missing = FakeDenoiser(available=False)
    w, session, sc, camera = _worker(missing)
    try:
        w.post(camera=camera, scene=sc, fraction=0.5)
        assert wait(lambda: w.messages)
        assert wait(lambda: "Denoise not available" in stats_line(w.latest()[2]))
        v = w.latest()[1]
        assert wait(lambda: w.latest()[1] > v + 3)  # frames go on
        assert len(w.messages) == 1 and "a test says so" in w.messages[0] and not missing.calls
        assert np.all(w.latest()[0] == 0.5) and w.error is None
    finally:
        w.stop()
    failing = FakeDenoiser(fail=True)
    w, session, sc, camera = _worker(failing)
    try:
        w.post(camera=camera, scene=sc, fraction=0.5)
        assert wait(lambda: len(failing.calls) >= 2, timeout=20)  # the next one is tried
        assert len(w.messages) == 1 and "denoising failed" in w.messages[0]  # said once
        assert np.all(w.latest()[0] == 0.5) and not w.latest()[2].get("denoised")
    finally:
        w.stop()


def test_worker_with_denoise_off_never_denoises():
    fake = FakeDenoiser()
    w, session, sc, camera = _worker(fake, denoise_on=False)
    try:
        w.post(camera=camera, scene=sc, fraction=0.5)
        assert wait(lambda: len(session.stepped) > 3 * worker_module.DENOISE_START_FRAMES)
        time.sleep(0.3)
        assert not fake.calls and w._denoise_thread is None
    finally:
        w.stop()


def test_worker_denoises_with_the_real_library():
    real_denoiser()
    sc, camera = red_wall()
    session = FakeSession(sc)
    w = ViewportWorker(lambda scene: session)  # the process-wide denoiser
    try:
        w.post(camera=camera, scene=sc, fraction=0.5)
        assert wait(lambda: w.latest()[2].get("denoised"), timeout=60)
        image = w.latest()[0]
        assert image.shape == (20, 24, 3) and np.isfinite(image).all() and not np.all(image == 0.5)
        assert w.latest()[2]["denoise_ms"] > 0 and w.messages == []
    finally:
        w.stop()
