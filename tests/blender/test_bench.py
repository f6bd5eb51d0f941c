"""``python -m benchmarks.bench`` end to end, shrunk by the hidden ``--tiny`` (one scene, 16-32 px).

Checks the JSON's structure, that every curve has points with the fields its chart needs, that the
charts and the summary exist; not the values (they depend on the machine)."""
import json
import math
import time
from types import SimpleNamespace

import pytest

from benchmarks.bench import main
from benchmarks.bench.driver import _profile
from benchmarks.bench.profiles import PROFILES
from ilv_engine.blender import reference

CURVE_KEYS = {"seconds", "relmse", "flip", "label"}
FRAME_KEYS = {"frame", "ms", "pixels"}


def _number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@pytest.fixture(scope="module")
def bench_run(tmp_path_factory):
    import bpy

    tmp = tmp_path_factory.mktemp("bench")
    saved = reference.CACHE
    reference.CACHE = str(tmp / "references")  # fresh references: the run renders them itself
    try:
        t0 = time.perf_counter()
        rc = main(["--tiny", "--out", str(tmp / "out")])
        seconds = time.perf_counter() - t0
    finally:
        reference.CACHE = saved
        bpy.ops.wm.read_factory_settings(use_empty=True)
    data = json.loads((tmp / "out" / "bench.json").read_text())
    return rc, seconds, tmp / "out", data


def test_bench_exits_cleanly_and_fast(bench_run):
    rc, seconds, _, data = bench_run
    assert rc == 0
    assert data["mode"] == "tiny" and data["schema"] == 1 and data["partial"] is False
    # a hang detector, not a speed gate: the tiny bench takes well under a minute on an idle
    # 2-core machine once its kernels are compiled; a fresh clone compiles them first, and CI
    # must pass with another process on a core (helpers saw 132 s at a load average of 7)
    assert seconds < 300, f"the tiny bench took {seconds:.0f} s"


def test_bench_json_records_its_settings(bench_run):
    _, _, _, data = bench_run
    s = data["settings"]
    for part in ("f12", "orbit", "scaling"):
        assert part in s
    assert s["f12"]["reference_samples"] > 0 and s["f12"]["resolution"] > 0
    assert s["orbit"]["reference_every"] >= 1
    assert data["oidn"]["available"] in (True, False) and "how" in data["oidn"]
    assert set(data["scenes"]) == set(s["scenes"]) and s["scenes"]
    assert any("reference has" in n for n in data["notes"])  # the tiny reference is < 2048 spp: said so


def test_f12_curves_have_points(bench_run):
    _, _, _, data = bench_run
    for name, entry in data["scenes"].items():
        f12 = entry["f12"]
        assert f12["reference"]["samples"] == data["settings"]["f12"]["reference_samples"]
        expected = {"rt", "ilv", "cycles"} | ({"cycles_oidn"} if data["oidn"]["available"] else set())
        assert set(f12["curves"]) == expected, name
        assert len(f12["curves"]["rt"]) == len(data["settings"]["f12"]["rt"]["gathers"])
        assert len(f12["curves"]["cycles"]) == len(data["settings"]["f12"]["cycles_samples"])
        for curve, pts in f12["curves"].items():
            assert pts, f"{name} f12 {curve} has no points"
            for p in pts:
                assert CURVE_KEYS <= set(p), (name, curve, p)
                assert _number(p["seconds"]) and p["seconds"] > 0 and _number(p["relmse"]) and _number(p["flip"])


def test_orbit_curves_have_frames_and_errors(bench_run):
    _, _, _, data = bench_run
    frames = data["settings"]["orbit"]["frames"]
    for name, entry in data["scenes"].items():
        orbit = entry["orbit"]
        refs = orbit["reference"]["frames"]
        assert refs[0] == 0 and refs[-1] == frames - 1 and len(refs) < frames
        expected = {"rt", "rc", "ilv", "cycles_1spp"} | ({"cycles_1spp_oidn"} if data["oidn"]["available"] else set())
        assert set(orbit["curves"]) == expected
        assert set(refs) | {0, 1} <= set(orbit["rt_frames"])
        for curve, pts in orbit["curves"].items():
            want = orbit["rt_frames"] if curve == "rt" else list(range(frames))
            assert [p["frame"] for p in pts] == want, (name, curve)
            for p in pts:
                assert FRAME_KEYS <= set(p) and _number(p["ms"]) and p["ms"] > 0
                if p["frame"] in refs:
                    assert _number(p["relmse"]) and _number(p["flip"]), (name, curve, p)
                else:
                    assert "relmse" not in p
        assert "records" in orbit["curves"]["ilv"][-1]


def test_table1_rows(bench_run):
    _, _, _, data = bench_run
    assert [r["scene"] for r in data["table1"]] == list(data["scenes"])
    for r in data["table1"]:
        for m in ("rt", "rc", "ilv", "cycles_1spp"):
            assert _number(r[m]["first_s"]) and _number(r[m]["next_s"]) and _number(r[m]["relmse_next"])
        for key in ("rt_over_ilv_next", "rc_over_ilv_next"):
            assert _number(r["ratios"][key]) and _number(r["paper"][key])


def test_scaling_curves_have_points(bench_run):
    _, _, _, data = bench_run
    sc, cfg = data["scaling"], data["settings"]["scaling"]
    assert sc["errors"] == []
    for part, key, values in (("resolution", "resolution", cfg["resolutions"]),
                              ("triangles", "level", cfg["levels"])):
        pts = sc[part]["points"]
        for method in ("rt", "rc", "ilv"):
            got = [p[key] for p in pts if p["method"] == method]
            assert got == values, (part, method)
        for p in pts:
            assert _number(p["first_ms"]) and _number(p["next_ms"]) and _number(p["peak_rss_mb"])
            assert _number(p["growth_mb"])
    tri = [p["triangles"] for p in sc["triangles"]["points"] if p["method"] == "rt"]
    assert tri == sorted(tri) and tri[0] < tri[-1]
    rec = sc["records"]["points"]
    assert [p["records"] for p in rec if p["kind"] == "diffuse"] == cfg["records"]["diffuse"]
    assert [p["records"] for p in rec if p["kind"] == "glossy"] == cfg["records"]["glossy"]
    for p in rec:
        assert _number(p["us_per_query"]) and _number(p["peak_rss_mb"])
    assert sc["memory"]["points"] and sc["memory"]["method"]
    caustic = sc["caustics"]["points"]  # issue 15: the caustic cache against photons
    assert [p["photons_shot"] for p in caustic] == cfg["caustics"]["photons"]
    for p in caustic:
        assert p["photons_stored"] > 0 and _number(p["build_seconds"]) and _number(p["cache_mb"])
        assert _number(p["estimate_us_per_point"]) and _number(p["growth_mb"])


def test_charts_and_summary_are_written(bench_run):
    _, _, out, data = bench_run
    names = set(data["charts"])
    for name in data["scenes"]:
        for stem in (f"f12_{name}", f"orbit_{name}"):
            assert {stem + ".png", stem + ".svg"} <= names
    assert {"scaling.png", "scaling.svg"} <= names
    for c in names:
        assert (out / c).stat().st_size > 1000, c
    md = (out / "summary.md").read_text()
    assert md == data["summary_markdown"]
    for heading in ("| scene | method | settings |", "| scene | RT | RT + RC | RC + 5D ILV |", "| axis | value |",
                    "| material | records |"):
        assert heading in md


def test_faults_part_runs_on_request(tmp_path):
    """``--parts faults`` (not a default part) at the tiny size: every long run has its row, with
    finite frames, no exception and its peak memory; the summary has the part's lines."""
    import bpy

    try:
        rc = main(["--tiny", "--parts", "faults", "--out", str(tmp_path)])
    finally:
        bpy.ops.wm.read_factory_settings(use_empty=True)
    data = json.loads((tmp_path / "bench.json").read_text())
    assert rc == 0 and data["settings"]["parts"] == ["faults"] and data["scenes"] == {}
    fa, cfg = data["faults"], data["settings"]["faults"]
    assert fa["errors"] == []
    (f12,) = fa["big_f12"]
    assert f12["triangles"] > 1000 and f12["finite_share"] == 1.0 and f12["mean"] > 0
    for key in ("build_seconds", "f12_seconds", "f12_peak_rss_mb", "rss_after_f12_mb", "rss_after_file_load_mb"):
        assert _number(f12[key]) and f12[key] > 0, key
    for kind, frames in (("random_views", cfg["random_views"]["count"]),
                         ("resize_storm", cfg["resize_storm"]["count"] * cfg["resize_storm"]["passes"])):
        assert [r["method"] for r in fa[kind]] == cfg[kind]["methods"]
        for r in fa[kind]:
            assert r["frames"] == frames and r["nonfinite_frames"] == 0 and r["exceptions"] == 0, r
            assert _number(r["ms_median"]) and _number(r["peak_rss_mb"]) and r["peak_rss_mb"] > 0
    assert "Fault runs" in data["summary_markdown"]


def _args(scenes, parts, **overrides):
    base = dict(tiny=True, quick=False, scenes=scenes, parts=parts, f12_resolution=None, orbit_resolution=None,
                reference_samples=None, budget_ms=None, still_s=None, viewport_resolution=None)
    return SimpleNamespace(**{**base, **overrides})


def test_every_part_takes_any_scene(tmp_path):
    """``--scenes`` takes sample names, stress_* names, a .blend and a builder .py for every part (issue 14)."""
    builder = tmp_path / "my_room.py"
    builder.write_text("def build(resolution=(64, 64)):\n    raise NotImplementedError\n")
    blend = tmp_path / "my_file.blend"
    blend.write_bytes(b"")  # a file's contents are Blender's to judge when the part opens it
    scenes = ["stress_thin_wall", str(builder), str(blend)]
    parts = ["f12", "orbit", "scaling", "faults", "stability", "viewport"]
    _, prof = _profile(_args(scenes, parts))
    assert prof["scenes"] == scenes and prof["stability"]["scenes"] == scenes and prof["viewport"]["scenes"] == scenes
    assert prof["scaling"]["scene"] == "stress_thin_wall"  # the scaling and faults parts take the first
    assert prof["faults"]["random_views"]["scene"] == prof["faults"]["resize_storm"]["scene"] == "stress_thin_wall"
    with pytest.raises(SystemExit, match="no such file"):
        _profile(_args([str(tmp_path / "missing.blend")], ["f12"]))
    with pytest.raises(SystemExit, match="unknown scene"):
        _profile(_args(["no_such_scene"], ["orbit"]))
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "my_room.py").write_text(builder.read_text())
    with pytest.raises(SystemExit, match="alike"):  # the outputs are named by the stem
        _profile(_args([str(builder), str(tmp_path / "sub" / "my_room.py")], ["f12"]))


def test_viewport_part_arguments():
    _, prof = _profile(_args(None, ["viewport"], reference_samples=128, budget_ms=[33.0, 250.0], still_s=2.5,
                             viewport_resolution=[640, 400]))
    vp = prof["viewport"]
    assert prof["parts"] == ["viewport"] and vp["reference_samples"] == prof["f12"]["reference_samples"] == 128
    assert vp["budgets_ms"] == [33.0, 250.0] and vp["still_s"] == 2.5 and vp["resolutions"] == [[640, 400]]
    _, prof = _profile(_args(None, None))
    assert "viewport" not in prof["parts"]  # not a default part (hours in the full mode)
    full = PROFILES["full"]["viewport"]
    assert full["resolutions"] == [[512, 512], [1280, 800]] and full["budgets_ms"] == [33, 100, 250]
    assert full["frames"] == full["orbit_frames"] == 40 and full["degrees"] == 20.0 and full["reference_every"] == 4
    assert full["reference_samples"] == 1024 and full["still_s"] == 10.0 and full["memory"]["resolution"] == [1280, 800]


def test_a_builder_scene_through_the_orbit_and_table1(tmp_path):
    """A user's builder .py (named by its stem) through the orbit and Table 1 at the tiny size."""
    import bpy

    builder = tmp_path / "my_box.py"
    builder.write_text("from sample_scenes import cornell_box_1\n\n\ndef build(resolution=(64, 64)):\n"
                       "    return cornell_box_1.build(resolution=resolution)\n")
    saved = reference.CACHE
    reference.CACHE = str(tmp_path / "references")
    try:
        rc = main(["--tiny", "--parts", "orbit", "table1", "--scenes", str(builder), "--out", str(tmp_path / "out")])
    finally:
        reference.CACHE = saved
        bpy.ops.wm.read_factory_settings(use_empty=True)
    data = json.loads((tmp_path / "out" / "bench.json").read_text())
    assert rc == 0 and list(data["scenes"]) == ["my_box"] and data["settings"]["scenes"] == [str(builder)]
    (row,) = data["table1"]
    assert row["scene"] == "my_box" and "paper" not in row and _number(row["ilv"]["relmse_next"])
    views = data["scenes"]["my_box"]["orbit"]["reference"]["views"]
    assert views and all(v["key"].startswith("my_box_") for v in views)
    assert {"orbit_my_box.png", "orbit_my_box.svg"} <= set(data["charts"]) and "| my_box |" in data["summary_markdown"]
