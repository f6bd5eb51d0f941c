"""``python -m benchmarks.bench --parts viewport --quick`` end to end (the CI smoke test of issue 14's equal-time
benchmark: Cornell Box 1 at 256 x 256, a 100 ms budget, 12 frames, a 64 spp reference a view, 3 s still against a
128 spp reference of the stopped view), with
its own reference cache; and the part's pure pieces (upscaling, the divider choice, the time to a threshold).

Checks the JSON's fields, that every figure is finite, that the frame times respect the budget loosely (a hard
floor: median < 4x the budget), that the charts and tables exist; not the values (they depend on the machine)."""

import numpy as np
import pytest

from benchmarks.bench.viewport import THRESHOLDS, choose_divider, divider_sizes, time_to, upscale
from blender_util import finite_number, non_finite_paths, run_bench

FRAME_KEYS = {"frame", "ms"}
ERROR_KEYS = {"relmse", "flip"}


_number, _non_finite = finite_number, non_finite_paths


@pytest.fixture(scope="module")
def viewport_run(tmp_path_factory):
    return run_bench(tmp_path_factory, "bench_viewport", ["--quick", "--parts", "viewport", "--still-reference-samples",
                                                          "128"])


def test_exits_cleanly(viewport_run):
    rc, seconds, _, data = viewport_run
    assert rc == 0 and data["mode"] == "quick" and data["partial"] is False
    assert data["settings"]["parts"] == ["viewport"] and not data["scenes"]  # the other parts did not run
    # a hang detector, not a speed gate: about 2.5 minutes on an idle 2-core machine once the kernels are compiled
    assert seconds < 900, f"the quick viewport part took {seconds:.0f} s"


def test_quick_profile_is_the_issues(viewport_run):
    _, _, _, data = viewport_run
    s = data["viewport"]["settings"]
    assert s["scenes"] == ["cornell_box_1"] and s["resolutions"] == [[256, 256]] and s["budgets_ms"] == [100]
    assert s["frames"] == 12 and s["reference_every"] == 4 and s["reference_samples"] == 64 and s["still_s"] == 3.0
    assert s["orbit_frames"] == 40 and s["degrees"] == 20.0
    assert s["still_reference_samples"] == 128  # (--still-reference-samples)


def test_every_figure(viewport_run):
    _, _, _, data = viewport_run
    vp = data["viewport"]
    assert _non_finite(vp) == []
    oidn = data["oidn"]["available"]
    (name,) = vp["scenes"]
    e = vp["scenes"][name]
    assert e["records_per_frame"] > 0 and e["denoise_start_frames"] >= 1
    (key,) = e["runs"]
    run = e["runs"][key]
    assert key == "256x256" and run["resolution"] == [256, 256] and run["frames"] == 12
    refs = run["reference"]["frames"]
    assert refs == [0, 4, 8, 11] and len(run["reference"]["views"]) == 4
    # the stopped view's own reference, of the samples asked, not the orbit's last (64 spp)
    assert run["reference"]["still"]["samples"] == 128 and run["reference"]["still"]["frame"] == 11
    assert run["reference"]["still"]["key"] != run["reference"]["views"][-1]["key"]
    timing = run["cycles_timing"]
    ladder = [d for d, _ in divider_sizes(256, 256)]
    assert [r["divider"] for r in timing["dividers"]] == ladder[:len(timing["dividers"])]
    assert timing["fixed_seconds"] > 0 and all(r["seconds"] > 0 and r["render_seconds"] >= 0
                                              for r in timing["dividers"])
    last = timing["dividers"][-1]  # timed up to the first divider whose render fits the budget, or the last
    assert last["divider"] == ladder[-1] or last["render_seconds"] * 1000 <= 100
    (budget,) = run["budgets"].values()
    assert budget["budget_ms"] == 100
    ilv = budget["ilv"]
    assert [p["frame"] for p in ilv["frames"]] == list(range(12))
    for p in ilv["frames"]:
        assert FRAME_KEYS <= set(p) and p["ms"] > 0 and p["pixels"] > 0
        assert (ERROR_KEYS <= set(p)) == (p["frame"] in refs), p
    # the budget is respected loosely: a hard floor against a session that ignores it
    assert ilv["ms_median"] < 4 * budget["budget_ms"], ilv["ms_median"]
    assert _number(ilv["relmse_mean"]) and _number(ilv["flip_mean"]) and ilv["records"] > 0
    cyc = budget["cycles"]
    assert cyc["divider"] in [r["divider"] for r in timing["dividers"]] and cyc["fits"] in (True, False)
    assert [p["frame"] for p in cyc["frames"]] == list(range(12))
    assert all(_number(cyc["frames"][k]["relmse"]) for k in refs)
    assert ("cycles_oidn" in budget) == oidn
    if oidn and budget["cycles_oidn"]["fits"]:
        assert all(_number(budget["cycles_oidn"]["frames"][k]["flip"]) for k in refs)
    assert budget["cycles_best"] in ("cycles", "cycles_oidn")
    assert _number(budget["ratios"]["relmse_mean"]) and budget["ratios"]["relmse_mean"] > 0
    still = budget["still"]
    assert still["steps"] >= 2 and still["ilv"] and still["messages"] == []
    secs = [p["seconds"] for p in still["ilv"]]
    assert secs == sorted(secs) and still["ilv"][-1]["step"] == still["steps"]  # the curve ends at the last step
    clock = max(secs + [p["seconds"] for p in still["ilv_oidn"]])
    assert clock >= data["viewport"]["settings"]["still_s"] * 0.999  # the still view ran its seconds
    for p in still["ilv"] + still["ilv_oidn"]:
        assert _number(p["relmse"]) and _number(p["flip"]) and p["step"] >= 1
    if e["denoiser"]["available"]:  # denoised as the viewport does it: after the start frames, once a second
        assert len(still["ilv_oidn"]) >= 1
        assert still["ilv_oidn"][0]["step"] >= e["denoise_start_frames"]
    else:
        assert still["ilv_oidn"] == [] and e["denoiser"]["message"]
    cs = run["still_cycles"]
    assert [p["samples"] for p in cs["cycles"]] == [2 ** i for i in range(len(cs["cycles"]))]
    assert set(cs["time_to"]) == {"cycles"} | ({"cycles_oidn"} if oidn else set())
    for m, tt in list(cs["time_to"].items()) + list(still["time_to"].items()):
        assert set(tt) == {str(t) for t in THRESHOLDS}, m
        assert all(v is None or v > 0 for v in tt.values()), m
    mem = vp["memory"]
    assert "error" not in mem, mem
    assert mem["resolution"] == [1280, 800] and _number(mem["growth_mb"]) and mem["peak_rss_mb"] >= mem["rss_before_mb"]
    assert _number(mem["engine_code_mb"]) and mem["engine_code_mb"] > 0  # numba and the kernels, loaded apart
    assert mem["records"] > 0


def test_charts_and_tables(viewport_run):
    _, _, out, data = viewport_run
    stems = {"viewport_cornell_box_1_256x256.png", "viewport_cornell_box_1_256x256.svg"}
    assert stems <= set(data["charts"])
    for chart in stems:
        assert (out / chart).stat().st_size > 1000
    md = (out / "summary.md").read_text()
    assert md == data["summary_markdown"] and "Viewport at equal frame time" in md
    assert "| cornell_box_1 | 256x256 | 100 ms |" in md and "Viewport memory (cornell_box_1, 1280 x 800" in md


def test_upscale_is_bilinear_on_pixel_centres():
    img = np.arange(2 * 3 * 3, dtype=np.float32).reshape(2, 3, 3)
    assert np.array_equal(upscale(img, 3, 2), img)
    big = upscale(img, 6, 4)
    assert big.shape == (4, 6, 3) and big.dtype == np.float32
    # a constant image stays constant; a ramp is sampled at the output pixel centres, clamped at the edges
    assert np.allclose(upscale(np.full((5, 7, 3), 0.25, np.float32), 20, 14), 0.25)
    ramp = np.tile(np.arange(4, dtype=np.float32)[None, :, None], (2, 1, 3))  # 2 rows of 0 1 2 3
    up = upscale(ramp, 8, 4)
    assert np.allclose(up[0, :, 0], [0, 0.25, 0.75, 1.25, 1.75, 2.25, 2.75, 3])  # centres 0.25 px apart, clamped
    assert np.allclose(big[:, :, 0].min(), img[:, :, 0].min()) and np.allclose(big.max(), img.max())


def test_divider_choice():
    assert divider_sizes(256, 256)[:3] == [(1, (256, 256)), (2, (128, 128)), (4, (64, 64))]
    assert divider_sizes(256, 256)[-1] == (32, (8, 8))  # no side under 8 pixels
    assert divider_sizes(1280, 800)[-1] == (64, (20, 12))
    assert divider_sizes(4, 4) == [(1, (4, 4))]
    timing = {"dividers": [{"divider": d, "size": [64 // d, 64 // d], "seconds": 0.02 + t, "render_seconds": t,
                            "oidn_seconds": 0.3 + t, "oidn_render_seconds": 0.2 + t}
                           for d, t in ((1, 0.4), (2, 0.12), (4, 0.03), (8, 0.01))]}
    c = choose_divider(timing, 100, False)
    assert c["divider"] == 4 and c["fits"] and c["render_ms"] == pytest.approx(30) and c["call_ms"] == pytest.approx(50)
    assert choose_divider(timing, 500, False)["divider"] == 1
    c = choose_divider(timing, 5, False)
    assert c["divider"] == 8 and not c["fits"]  # nothing fits: the largest divider, said so
    c = choose_divider(timing, 250, True)
    assert c["divider"] == 4 and c["fits"] and c["denoise"]
    assert not choose_divider(timing, 100, True)["fits"]
    del timing["dividers"][0]["oidn_seconds"], timing["dividers"][0]["oidn_render_seconds"]  # not timed at /1
    assert choose_divider(timing, 1000, True)["divider"] == 2
    for row in timing["dividers"]:  # no denoised call timed at all: none fits, said so
        row.pop("oidn_seconds", None), row.pop("oidn_render_seconds", None)
    c = choose_divider(timing, 1000, True)
    assert not c["fits"] and c["render_ms"] is None and c["divider"] == 8


def test_time_to_threshold():
    pts = [{"seconds": 0.1, "relmse": 0.5}, {"seconds": 0.4, "relmse": 0.009}, {"seconds": 0.9, "relmse": 0.011},
           {"seconds": 2.0, "relmse": 0.002}]
    assert time_to(pts, 0.01) == 0.4 and time_to(pts, 0.003) == 2.0 and time_to(pts, 0.001) is None
    assert time_to([], 0.01) is None
