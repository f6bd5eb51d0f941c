"""Finding 7 of issue 19: the command line (``python -m ilv_engine``) given bad input.

Each user error ends with one line on stderr (``python -m ilv_engine CMD: error: ...``), exit code 2,
no traceback, and nothing rendered or written; a .blend renders with the ILV Preview settings saved
in it. The flags, the scene path and the outputs are checked before ``bpy`` is imported, so most cases
take about a second.
"""
import json
import os

import numpy as np
import pytest

from faultlib import cli, run_script

BOUND = 120  # seconds: a hang detector, far above the few seconds each case takes


def assert_user_error(run, *needles):
    """Exit code 2, one line on stderr that says ``error:`` and each needle, no traceback."""
    assert not run.timed_out, f"did not end within the bound:\n{run.text[-2000:]}"
    assert "Traceback" not in run.text, run.text[-3000:]
    assert run.rc == 2, f"exit code {run.rc}:\n{run.text[-2000:]}"
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0], run.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


@pytest.fixture(scope="module")
def blends(tmp_path_factory):
    """``settings.blend`` (saved with the add-on registered: 16 samples, 2 light samples, ILV with
    4 x 8 record cells, 4 x 8 pixel cells, 8 x 8 px), ``nan_camera.blend`` (the camera at x = NaN)
    and ``truncated.blend`` (the first 3,000 bytes of the first)."""
    d = tmp_path_factory.mktemp("blends")
    run = run_script(f"""
        from ilv_engine.blender.scenes import load_scene
        scene = load_scene("cornell_box_1", (8, 8))
        scene.render.engine = "ILV_PREVIEW"
        props = scene.ilv_preview
        props.method, props.pixel_samples, props.light_samples = "ILV", 16, 2
        props.record_gather_m, props.record_gather_n, props.gather_m, props.gather_n = 4, 8, 4, 8
        bpy.ops.wm.save_as_mainfile(filepath={str(d / "settings.blend")!r})
        scene.camera.location.x = float("nan")
        bpy.ops.wm.save_as_mainfile(filepath={str(d / "nan_camera.blend")!r})
    """, BOUND)
    run.assert_clean()
    (d / "truncated.blend").write_bytes((d / "settings.blend").read_bytes()[:3000])
    return d


BAD_FLAGS = [
    (["render", "cornell_box_1", "--resolution", "0", "0"], "--resolution"),
    (["render", "cornell_box_1", "--resolution", "-5", "10"], "--resolution"),
    (["render", "cornell_box_1", "--resolution", "100000", "10"], "--resolution"),
    (["render", "cornell_box_1", "--samples", "0"], "--samples"),
    (["render", "cornell_box_1", "--light-samples", "-3"], "--light-samples"),
    (["render", "cornell_box_1", "--method", "ilv", "--record-gather", "0", "0"], "--record-gather"),
    (["render", "cornell_box_1", "--gather", "8", "0"], "--gather"),
    (["render", "cornell_box_1", "--seed", "-1"], "--seed"),
    (["render", "cornell_box_1", "--threads", "0"], "--threads"),
    (["render", "cornell_box_1", "--samples", "2.5"], "--samples"),
    (["orbit", "cornell_box_1", "--frames", "0"], "--frames"),
    (["orbit", "cornell_box_1", "--degrees", "nan"], "--degrees"),
    (["orbit", "cornell_box_1", "--fraction", "0"], "--fraction"),
    (["orbit", "cornell_box_1", "--fraction", "1.5"], "--fraction"),
    (["orbit", "cornell_box_1", "--budget-ms", "-1"], "--budget-ms"),
    (["cycles", "cornell_box_1", "--samples", "0"], "--samples"),
    (["accuracy", "cornell_box_1", "--reference-samples", "0"], "--reference-samples"),
]


@pytest.mark.parametrize("args,flag", BAD_FLAGS, ids=[" ".join(a[2:]) or a[0] for a, _ in BAD_FLAGS])
def test_flags_out_of_range_are_refused_in_one_line(tmp_path, args, flag):
    """Finding 7: --resolution 0 0 / -5 10 (were silently 4 x 4, 4 x 10), --samples 0 (was silently 4),
    --light-samples -3, --record-gather 0 0, --seed -1, orbit --frames 0 (were tracebacks) and the other
    counts, angles and budgets out of range: one line naming the flag, exit code 2, nothing written."""
    out = tmp_path / ("frames" if args[0] == "orbit" else "out.exr")
    run = cli(*args, "--out", out, timeout=BOUND)
    assert_user_error(run, f"argument {flag}")
    assert not out.exists()


def test_outputs_that_cannot_be_written_are_refused_before_rendering(tmp_path):
    """Finding 7: an --out under a file, an --out or --json that is a folder, an orbit --out that is a
    file failed with a traceback after the render: now one line before anything renders."""
    a_file, a_folder = tmp_path / "a_file", tmp_path / "a_folder"
    a_file.write_text("x")
    a_folder.mkdir()
    out = tmp_path / "out.exr"
    for args, needle in [(["--out", a_file / "x.exr"], "is a file, not a folder"),
                         (["--out", a_folder], "is a folder, not a file"),
                         (["--out", out, "--json", a_folder], "--json"),
                         (["--out", out, "--json", a_file / "s.json"], "--json")]:
        assert_user_error(cli("render", "cornell_box_1", "--resolution", 8, 8, *args, timeout=BOUND), needle)
        assert not out.exists(), args
    assert_user_error(cli("orbit", "cornell_box_1", "--resolution", 8, 8, "--out", a_file, timeout=BOUND),
                      "is a file, not a folder")
    assert a_file.read_text() == "x"


def test_scene_files_that_cannot_be_opened_give_one_line(tmp_path, blends):
    """Finding 7: missing, truncated and non-.blend scene files gave Blender's message and a traceback:
    now one line naming the file (and Blender's reason), exit code 2."""
    (tmp_path / "text.blend").write_text("not a blend file")
    (tmp_path / "notes.txt").write_text("hello")
    out = tmp_path / "out.exr"
    for scene, needle in [(tmp_path / "missing.blend", "no such file"),
                          (tmp_path / "text.blend", "Blender cannot open it"),
                          (blends / "truncated.blend", "Blender cannot open it"),
                          (tmp_path / "notes.txt", "expected a .blend"),
                          (tmp_path, "is a folder"),
                          ("no_such_scene", "unknown scene")]:
        run = cli("render", scene, "--out", out, timeout=BOUND)
        assert_user_error(run, needle)
        assert not out.exists()


def test_a_camera_that_is_not_finite_is_named(tmp_path, blends):
    """Finding 7: a NaN camera gave "singular 4 x 4 matrix" and a traceback: now "the camera's transform
    is not finite", exit code 2, for a render and an orbit."""
    run = cli("render", blends / "nan_camera.blend", "--out", tmp_path / "out.exr", timeout=BOUND)
    assert_user_error(run, "the camera's transform is not finite")
    run = cli("orbit", blends / "nan_camera.blend", "--frames", 2, "--out", tmp_path / "frames", timeout=BOUND)
    assert_user_error(run, "the camera's transform is not finite")
    assert not (tmp_path / "out.exr").exists() and not list((tmp_path / "frames").glob("*.exr"))


def test_compare_of_unusable_images_gives_one_line(tmp_path):
    """Finding 7: compare of images of different sizes ended in a broadcast traceback; a missing or
    non-EXR image too: now one line naming both sizes / the file, exit code 2."""
    from ilv_engine.imageio import write_exr

    small, wide = tmp_path / "small.exr", tmp_path / "wide.exr"
    write_exr(small, {"": np.full((8, 8, 3), 0.5, np.float32)})
    write_exr(wide, {"": np.full((8, 16, 3), 0.5, np.float32)})
    (tmp_path / "text.exr").write_text("not an image")
    assert_user_error(cli("compare", small, wide, timeout=BOUND), "8 x 8", "16 x 8")
    assert_user_error(cli("compare", small, tmp_path / "missing.exr", timeout=BOUND), "no such file")
    assert_user_error(cli("compare", tmp_path / "text.exr", small, timeout=BOUND), "text.exr")
    cli("compare", small, small, timeout=BOUND).assert_clean()  # the good case still works


def test_a_blend_renders_with_its_saved_settings_and_flags_override_them(tmp_path, blends):
    """Finding 7: the command line ignored the ILV Preview settings saved in a .blend (16 samples
    rendered with 4): now the saved samples, light samples, gathers and method are used, as
    ``blender -b SCENE.blend -E ILV_PREVIEW`` uses them, and command-line flags override them."""
    js = tmp_path / "saved.json"
    run = cli("render", blends / "settings.blend", "--out", tmp_path / "saved.exr", "--json", js, timeout=BOUND)
    run.assert_clean()
    stats = json.loads(js.read_text())
    st = stats["settings"]
    assert (st["pixel_samples"], st["light_samples"], st["gather_m"], st["gather_n"]) == (16, 2, 4, 8)
    assert stats["method"] == "ilv" and (stats["width"], stats["height"]) == (8, 8)
    assert "not available" not in run.text  # the engine of the .blend is known (no Blender ERROR line)
    assert np.isfinite(stats["mean_radiance"]) and stats["mean_radiance"] > 0
    js = tmp_path / "flags.json"
    cli("render", blends / "settings.blend", "--method", "rt", "--samples", 2, "--gather", 2, 4, "--out",
        tmp_path / "flags.exr", "--json", js, timeout=BOUND).assert_clean()
    stats = json.loads(js.read_text())
    st = stats["settings"]
    assert (st["pixel_samples"], st["light_samples"], st["gather_m"], st["gather_n"]) == (2, 2, 2, 4)
    assert stats["method"] == "rt"


def test_resolution_range_is_blenders(factory):
    """Finding 7: the command line refuses exactly the resolutions Blender would clamp silently."""
    from ilv_engine.cli import RESOLUTION_RANGE

    props = factory.types.RenderSettings.bl_rna.properties
    for axis in ("resolution_x", "resolution_y"):
        assert RESOLUTION_RANGE == (props[axis].hard_min, props[axis].hard_max)


def test_internal_errors_are_one_line_unless_debugging(tmp_path, monkeypatch, capsys):
    """Finding 7 (no traceback for any error): an unexpected exception prints one line "internal error:
    ..." and exits with 1; with ILV_PREVIEW_DEBUG=1 (or --debug) its traceback is printed too."""
    from ilv_engine import cli as cli_module
    from ilv_engine.imageio import write_exr

    image = tmp_path / "a.exr"
    write_exr(image, {"": np.full((4, 4, 3), 0.5, np.float32)})

    def broken(img, ref):
        raise RuntimeError("a bug in the metrics")

    monkeypatch.setattr(cli_module, "errors", broken)
    monkeypatch.delenv("ILV_PREVIEW_DEBUG", raising=False)
    with pytest.raises(SystemExit) as exc:
        cli_module.main(["compare", str(image), str(image)])
    err = capsys.readouterr().err
    assert exc.value.code == 1 and "Traceback" not in err
    assert err.strip().splitlines() == [
        "python -m ilv_engine compare: internal error: RuntimeError: a bug in the metrics "
        "(run with --debug or ILV_PREVIEW_DEBUG=1 for the traceback)"]
    monkeypatch.setenv("ILV_PREVIEW_DEBUG", "1")
    with pytest.raises(SystemExit) as exc:
        cli_module.main(["compare", str(image), str(image)])
    err = capsys.readouterr().err
    assert exc.value.code == 1 and "Traceback" in err and "a bug in the metrics" in err
    assert os.path.exists(image)
