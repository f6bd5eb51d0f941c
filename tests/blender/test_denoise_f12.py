"""F12 and ``render --denoise`` with Blender's OpenImageDenoise: Combined denoised, the Cycles-named passes
("Noisy Image", "Denoising Albedo", "Denoising Normal"), registered only while Denoise is on; a missing library
gives a warning and the undenoised image."""
import json

import numpy as np
import pytest

from ilv_engine import denoise
from ilv_engine.blender import final_render
from ilv_engine.cli import main
from ilv_engine.imageio import read_exr

import sample_scenes
from blender_util import StandInEngine, fast_settings, render_with_engine


def _rgb(ch, prefix):
    return np.stack([ch[f"{prefix}{c}"] for c in "RGB"], -1)


def _roughness(image):
    """Mean |Laplacian| of the luminance: what noise adds and a denoiser takes away."""
    y = image.mean(-1)
    return float(np.abs(4 * y[1:-1, 1:-1] - y[:-2, 1:-1] - y[2:, 1:-1] - y[1:-1, :-2] - y[1:-1, 2:]).mean())


@pytest.fixture
def missing_library():
    """The process-wide denoiser replaced by one whose library search finds nothing."""
    before = denoise._DENOISER["it"]
    denoise._DENOISER["it"] = denoise.Denoiser(finder=lambda: None)
    yield
    denoise._DENOISER["it"] = before


def test_f12_denoises_combined_and_keeps_the_noisy_image(addon, factory, tmp_path):
    bpy = factory
    assert denoise.get_denoiser().available, denoise.get_denoiser().message  # the bpy wheel ships it
    scene = fast_settings(sample_scenes.build("cornell_box_1", resolution=(48, 48)), samples=1)
    scene.ilv_preview.method = "RT"  # the same seed gives the same image: the second render's is comparable
    scene.ilv_preview.use_denoising = True
    ch = read_exr(render_with_engine(bpy, scene, tmp_path / "denoised.exr", multilayer=True))
    layer = scene.view_layers[0].name + "."
    combined = _rgb(ch, layer + "Combined.")
    noisy = _rgb(ch, layer + "Noisy Image.")
    assert f"{layer}Noisy Image.A" in ch  # RGBA, as Cycles' Noisy Image
    albedo = _rgb(ch, layer + "Denoising Albedo.")
    normal = np.stack([ch[f"{layer}Denoising Normal.{c}"] for c in "XYZ"], -1)
    assert np.isfinite(combined).all() and np.isfinite(noisy).all()
    assert _roughness(combined) < 0.5 * _roughness(noisy)  # the noise is gone, the light stays
    assert combined.mean() == pytest.approx(noisy.mean(), rel=0.1)
    assert 0 <= albedo.min() and albedo.max() <= 1 and albedo.mean() > 0.2
    length = np.linalg.norm(normal, axis=-1)
    assert np.median(length) == pytest.approx(1.0, abs=0.05)  # unit shading normals where the walls are
    # without Denoise: the image is the noisy one of the same seed, and no denoising pass is written
    scene.ilv_preview.use_denoising = False
    ch = read_exr(render_with_engine(bpy, scene, tmp_path / "plain.exr", multilayer=True))
    np.testing.assert_allclose(_rgb(ch, layer + "Combined."), noisy, atol=1e-5)
    assert not [k for k in ch if "Noisy Image" in k or "Denoising" in k]


def test_denoise_passes_are_registered_only_while_denoise_is_on(addon, factory):
    bpy = factory
    scene = sample_scenes.build("cornell_box_1", resolution=(8, 8))

    class Registry:
        def __init__(self):
            self.names = []

        def register_pass(self, _scene, _layer, name, channels, chan_id, kind):
            self.names.append((name, channels, chan_id, kind))

    for on in (False, True):
        scene.ilv_preview.use_denoising = on
        reg = Registry()
        final_render.register_passes(reg, scene, scene.view_layers[0])
        names = {n for n, *_ in reg.names}
        assert ({"Noisy Image", "Denoising Albedo", "Denoising Normal"} <= names) == on
    assert ("Noisy Image", 4, "RGBA", "COLOR") in reg.names and ("Denoising Normal", 3, "XYZ", "VECTOR") in reg.names
    assert bpy.context.scene is scene


def test_f12_without_the_library_warns_and_writes_the_undenoised_image(addon, factory, missing_library):
    bpy = factory
    scene = fast_settings(sample_scenes.build("cornell_box_1", resolution=(16, 16)), samples=1)
    scene.ilv_preview.use_denoising = True
    engine = StandInEngine()
    final_render.render_final(engine, bpy.context.evaluated_depsgraph_get())
    warnings = [m for level, m in engine.reports if "WARNING" in level]
    assert any("OpenImageDenoise not available" in m and "undenoised" in m for m in warnings), engine.reports
    assert not any("ERROR" in level for level, _ in engine.reports)
    assert "Noisy Image" not in engine.added  # no pass that nothing fills
    rgba = engine.results[0].layers[0].passes["Combined"].rect
    assert rgba[:, :3].mean() > 0.05 and np.isfinite(rgba).all()


def test_f12_with_denoise_stand_in_engine_fills_the_passes(addon, factory):
    bpy = factory
    scene = fast_settings(sample_scenes.build("cornell_box_2", resolution=(16, 16)), samples=1)
    scene.ilv_preview.use_denoising = True
    engine = StandInEngine()
    final_render.render_final(engine, bpy.context.evaluated_depsgraph_get())
    assert {"Noisy Image", "Denoising Albedo", "Denoising Normal"} <= set(engine.added)
    passes = engine.results[0].layers[0].passes
    noisy = passes["Noisy Image"].rect
    assert noisy.shape == (256, 4) and np.all(noisy[:, 3] == 1)
    assert not np.allclose(passes["Combined"].rect[:, :3], noisy[:, :3])
    assert any("denoised" in s for s in engine.stats)


def test_cli_render_denoise_writes_the_same_layers(factory, tmp_path):
    out, js = tmp_path / "cb1.exr", tmp_path / "cb1.json"
    main(["render", "cornell_box_1", "--resolution", "24", "24", "--samples", "1", "--gather", "4", "8",
          "--denoise", "--out", str(out), "--json", str(js)])
    stats = json.loads(js.read_text())
    assert stats["denoised"] is True and stats["settings"]["denoise"] is True
    ch = read_exr(out)
    assert {"R", "Noisy Image.R", "Denoising Albedo.R", "Denoising Normal.R", "Diffuse Direct.R"} <= set(ch)
    combined, noisy = _rgb(ch, ""), _rgb(ch, "Noisy Image.")
    assert _roughness(combined) < 0.5 * _roughness(noisy)
