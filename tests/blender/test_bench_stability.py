"""``python -m benchmarks.bench --parts stability`` end to end at the hidden ``--tiny`` size (two stress
cases, 16-24 px, the motion cut to 4 frames), with its own reference cache.

Checks the JSON's structure, that every figure is finite and in its range, that the chart and the
tables exist, and the part's scene arguments; not the values (they depend on the machine)."""
import math
from types import SimpleNamespace

import pytest

from benchmarks.bench.driver import _profile
from benchmarks.bench.stability import MITIGATIONS, toggled
from blender_util import finite_number, non_finite_paths, run_bench
from ilv_engine.ilv import ILVSettings
from ilv_engine.settings import RenderSettings

IMAGE_KEYS = {"seconds", "relmse", "flip", "worst_1pct", "blotch"}
ORBIT_KEYS = {"frames", "relmse_mean", "flip_mean", "flicker", "flicker_ratio", "reference_flicker", "mask_share",
              "per_pair_flicker", "ms_first"}


_number, _non_finite = finite_number, non_finite_paths


@pytest.fixture(scope="module")
def stability_run(tmp_path_factory):
    return run_bench(tmp_path_factory, "bench_stability", ["--tiny", "--parts", "stability"])


def test_exits_cleanly(stability_run):
    rc, seconds, _, data = stability_run
    assert rc == 0 and data["mode"] == "tiny" and data["partial"] is False
    assert data["settings"]["parts"] == ["stability"] and not data["scenes"]  # the other parts did not run
    # a hang detector, not a speed gate: about 1 minute once the kernels are compiled (a warm-up compiles
    # them first: another minute on a fresh clone), 3 minutes at a load average of 3 on 2 cores
    assert seconds < 900, f"the tiny stability part took {seconds:.0f} s"


def test_every_case_and_figure(stability_run):
    _, _, _, data = stability_run
    st = data["stability"]
    cfg = st["settings"]
    assert list(st["cases"]) == cfg["scenes"] and len(cfg["scenes"]) == 2
    assert _non_finite(st) == []
    oidn = data["oidn"]["available"]
    for name, c in st["cases"].items():
        assert isinstance(c["failure"], str) and c["failure"], name
        assert c["motion"]["kind"] in ("orbit", "zoom") and c["motion"] == c["orbit"]["motion"]
        f12 = c["f12"]["methods"]
        assert set(f12) == {"rt", "ilv", "rt_equal_time", "cycles_equal_time"} | (
            {"cycles_equal_time_oidn"} if oidn else set()), name
        for m, p in f12.items():
            assert IMAGE_KEYS <= set(p) and all(_number(p[k]) for k in IMAGE_KEYS), (name, m, p)
            assert p["seconds"] > 0 and 0.0 <= p["blotch"] <= 1.0 + 1e-9, (name, m)
            assert p["worst_1pct"] >= p["relmse"] * (1 - 1e-6), (name, m)  # the worst 1 % are no better than all
        assert f12["ilv"]["records"] > 0 and f12["rt_equal_time"]["pixel_samples"] >= 1
        assert f12["cycles_equal_time"]["samples"] >= 1
        o = c["orbit"]
        n, hold = o["frames"], o["hold_frames"]
        assert n == cfg["frames"] and hold == cfg["hold_frames"] and len(o["reference"]["views"]) == n
        assert _number(o["reference"]["flicker"]) and o["reference"]["flicker"] > 0
        assert set(o["methods"]) == {"rt", "rc", "ilv", "cycles_1spp"} | ({"cycles_1spp_oidn"} if oidn else set())
        for m, v in o["methods"].items():
            session = not m.startswith("cycles")
            assert ORBIT_KEYS <= set(v), (name, m)
            assert [p["frame"] for p in v["frames"]] == list(range(n + hold if session else n)), (name, m)
            for p in v["frames"]:
                assert _number(p["ms"]) and p["ms"] > 0 and _number(p["relmse"]) and _number(p["flip"]), (name, m, p)
            assert len(v["per_pair_flicker"]) == n - 1 and v["flicker"] >= 0 and v["flicker_ratio"] > 0, (name, m)
            assert 0 < v["mask_share"] <= 1, (name, m)
            assert math.isclose(v["flicker_ratio"], v["flicker"] / v["reference_flicker"], rel_tol=1e-6)
            assert ("hold" in v) == session, (name, m)
            if session:
                assert v["hold"]["frames"] == hold and _number(v["hold"]["relmse_last"]) and v["hold"]["flicker"] >= 0
        assert o["methods"]["ilv"]["records"] > 0


def test_every_mitigation_toggled(stability_run):
    _, _, _, data = stability_run
    mits = data["stability"]["settings"]["mitigations"]
    assert set(mits) == set(MITIGATIONS)
    for name, c in data["stability"]["cases"].items():
        assert list(c["mitigations"]) == mits
        for m, v in c["mitigations"].items():
            assert v["state"] == toggled(m)[0]
            assert (v["f12"] is not None) == MITIGATIONS[m][3], (name, m)
            if v["f12"]:
                assert all(_number(v["f12"][k]) for k in IMAGE_KEYS) and v["f12"]["records"] > 0, (name, m)
            assert len(v["orbit"]["frames"]) == c["orbit"]["frames"] + c["orbit"]["hold_frames"]
            assert _number(v["orbit"]["flicker_ratio"]) and _number(v["orbit"]["hold"]["relmse_last"]), (name, m)


def test_chart_and_tables(stability_run):
    _, _, out, data = stability_run
    assert {"stability.png", "stability.svg"} <= set(data["charts"])
    for chart in ("stability.png", "stability.svg"):
        assert (out / chart).stat().st_size > 0
    md = (out / "summary.md").read_text()
    assert md == data["summary_markdown"] and "Stability (`--parts stability`)" in md
    for name, c in data["stability"]["cases"].items():
        short = name.removeprefix("stress_")
        assert f"| {short} | {c['failure']} |" in md
        for m in c["mitigations"]:
            assert f"| {short} | {m} {c['mitigations'][m]['state']} |" in md


def test_toggled_is_the_opposite_of_the_defaults():
    for m, (where, on, off, _) in MITIGATIONS.items():
        state, rt_over, ilv_over = toggled(m)
        defaults = ILVSettings() if where == "ilv" else RenderSettings()
        overrides = ilv_over if where == "ilv" else rt_over
        assert (rt_over if where == "ilv" else ilv_over) == {}
        default_off = all(getattr(defaults, k) == v for k, v in off.items())
        assert overrides == (on if default_off else off) and state == ("on" if default_off else "off"), m
        # the toggled settings are valid and differ from the defaults
        toggled_settings = type(defaults)(**overrides)
        assert any(getattr(toggled_settings, k) != getattr(defaults, k) for k in overrides), m


def _args(scenes, parts):
    return SimpleNamespace(tiny=True, quick=False, scenes=scenes, parts=parts, f12_resolution=None,
                           orbit_resolution=None, reference_samples=None)


def test_scene_arguments(tmp_path):
    builder = tmp_path / "my_room.py"
    builder.write_text("def build(resolution=(64, 64)):\n    raise NotImplementedError\n")
    _, prof = _profile(_args(["stress_thin_wall", "cornell_box_1", str(builder)], ["stability"]))
    assert prof["stability"]["scenes"] == ["stress_thin_wall", "cornell_box_1", str(builder)]
    _, prof = _profile(_args([str(builder)], ["f12", "stability"]))  # every part takes a file (issue 14)
    assert prof["scenes"] == prof["stability"]["scenes"] == [str(builder)]
    with pytest.raises(SystemExit, match="unknown scene"):
        _profile(_args(["no_such_scene"], ["stability"]))
    _, prof = _profile(_args(None, None))
    assert "stability" not in prof["parts"]  # not a default part
