"""The command line end to end on a sample scene (tiny sizes)."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from ilv_engine.cli import main
from ilv_engine.imageio import read_exr, read_rgb


def test_render_writes_exr_passes_and_stats(factory, tmp_path):
    out, js = tmp_path / "cb1.exr", tmp_path / "cb1.json"
    main(["render", "cornell_box_1", "--method", "ilv", "--resolution", "16", "16", "--out", str(out),
          "--json", str(js), "--record-gather", "8", "16", "--diagnostics"])
    stats = json.loads(js.read_text())
    for key in ("seconds", "method", "width", "height", "rays", "records_created", "records_reused",
                "mean_weight", "bytes_per_record"):
        assert key in stats
    assert stats["method"] == "ilv" and stats["width"] == stats["height"] == 16 and stats["rays"] > 0
    ch = read_exr(out)
    assert {"R", "G", "B", "Diffuse Direct.R", "Diffuse Indirect.R", "ILV Weight.R", "ILV Records.R"} <= set(ch)
    img = read_rgb(out)
    assert np.isfinite(img).all() and img.mean() > 0.05


def test_orbit_writes_frames_and_per_frame_stats(factory, tmp_path):
    js = tmp_path / "orbit.json"
    main(["orbit", "cornell_box_1", "--method", "ilv", "--frames", "3", "--degrees", "4", "--resolution", "16",
          "16", "--out", str(tmp_path / "frames"), "--json", str(js), "--fraction", "0.2",
          "--record-gather", "8", "16"])
    stats = json.loads(js.read_text())
    assert len(stats["frames"]) == 3
    for f in stats["frames"]:
        assert {"ms", "pixels", "records_created", "records_reused"} <= set(f)
    assert stats["frames"][0]["pixels"] == 256 and stats["frames"][1]["pixels"] == round(0.2 * 256)
    for k in range(3):
        assert read_rgb(tmp_path / "frames" / f"frame_{k:04d}.exr").shape == (16, 16, 3)


def test_help_lists_the_product_commands_only(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert "{render,orbit,accuracy,cycles,compare}" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:  # the benchmarks left the product (benchmarks/)
        main(["bench", "--tiny"])
    assert exc.value.code == 2


def test_module_entry_point_runs_without_the_benchmarks():
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    proc = subprocess.run([sys.executable, "-m", "ilv_engine", "--help"], cwd=root, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "render" in proc.stdout and "accuracy" in proc.stdout
    probe = "import sys, ilv_engine.cli; print(sorted(m for m in sys.modules if m.startswith('benchmarks')))"
    proc = subprocess.run([sys.executable, "-c", probe], cwd=root, capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout.strip() == "[]", proc.stdout + proc.stderr


def test_the_stability_flags_override_the_saved_settings(addon, factory):
    """--leak-guard / --no-leak-guard (and the other mitigations' flags) override what the scene saved;
    without them the saved value stays."""
    from ilv_engine.cli import build_parser, ilv_settings_for
    from sample_scenes import build

    scene = build("cornell_box_1", resolution=(16, 16))
    scene.ilv_preview.leak_guard = True
    scene.ilv_preview.neighbour_clamping = True
    parse = build_parser().parse_args
    saved = ilv_settings_for(scene, parse(["render", "cornell_box_1", "--out", "x.exr"]))
    assert saved.leak_guard and saved.neighbour_clamping and not saved.clamp_extrapolation
    off = ilv_settings_for(scene, parse(["render", "cornell_box_1", "--out", "x.exr", "--no-leak-guard",
                                         "--no-neighbour-clamping", "--clamp-extrapolation"]))
    assert not off.leak_guard and not off.neighbour_clamping and off.clamp_extrapolation
    orbit = ilv_settings_for(scene, parse(["orbit", "cornell_box_1", "--out", "d", "--no-leak-guard"]))
    assert not orbit.leak_guard and orbit.neighbour_clamping
