"""The stability bounds (issue 16): every stress case, every method, held to the figures measured on it.

For each case of ``sample_scenes.STRESS_SCENES``, at a small size and the bench's tiny settings
(``benchmarks/bench/profiles.py`` "tiny": ``rt_settings`` / ``ilv_settings``, every other setting at
its default: ``RenderSettings()``, ``ILVSettings()``) with ``threads=1``, so that every figure is
deterministic (one thread fills the ILV cache in a fixed order from a fixed seed):

* F12 (``methods.render``) rt and ilv at 32 x 32 against a Cycles reference of 256 spp;
* the orbit (``camera_path`` of the case's motion, cut to its first 6 frames at the case's speed, then
  2 frames of the last view held still) through ``ViewportSession`` for rt, rc and ilv at 24 x 24, each
  frame against a Cycles reference of that view (64 spp; the bench's ``view_reference``);
* the figures are the bench's (``benchmarks.bench.stability``: ``image_figures`` for the F12,
  ``_orbit_figures`` for the orbit: mean relMSE and HDR-FLIP over the motion and
  ``flicker.temporal_flicker``'s ratio to the reference orbit's own flicker).

The references are rendered into a module-scoped temporary cache (a fresh clone renders its own).

Tests: every image of every method is finite and >= 0; each figure of :data:`BOUNDS` is within its
bound; the render is deterministic (the premise of tight bounds); thin_wall's ILV does not leak light
into the unlit room (:data:`THIN_WALL_MEAN_RATIO`).

BOUNDS: case -> figure -> bound = the measured value x 1.25 + a small absolute floor
(:data:`FLOORS`, which matters only where the measured value is near 0), the measured value in the
comment beside it. They were measured with the command below on the defaults chosen from the
bench (the leak guard on, the other mitigations off; before that, with every mitigation off, twice
and again after later commits, with the same figures to the last digit). The
margin is for another machine's floating point (another CPU's Cycles, embree and numba kernels) and
is far below the failures the bounds are for (a deliberate break, max_radius_pixels=1e9 and
min_radius_pixels=16, took thin_wall's F12 ilv relMSE from 0.085 to 0.18 and zoom's orbit ilv
relMSE from 0.061 to 0.52). The whole file takes ~105 s on 2 cores at a load average of 3.5 (3-4
min at 5 while its kernels recompile). When a default changes (the lead sets them from the bench),
re-measure and paste:

    .venv/bin/python tests/blender/test_stability.py --measure

(prints each case's figures, the table, and the ``BOUNDS`` dict to paste here; ``--repeat 2``
measures twice and says whether the figures agree, ``--cases stress_zoom ...`` measures only those).

Re-measured for issue 14 (accumulation, surface-aware holes, the subpixel filter, the sample floor): of the
orbit relMSE means, emissive_mesh's fell (rc 1.79 -> 0.91, ilv 1.95 -> 1.42), small_source's too (rc 1.20 ->
0.79, ilv 1.25 -> 0.39), zoom's rc 0.81 -> 0.072; zoom's ilv rose, 0.078 -> 0.94 (looked at with this issue's first version, at
1.05: one ILV lookup of frame 2 returned 12.2 where Cycles shows 0.3, W 0.25, and that point stayed in view
for frame 3); before, the same kind of outlier fell on the rc orbit instead. Its relMSE bound would no longer catch
the break above there (not re-run); its HDR-FLIP and flicker bounds are as tight as before.

Re-measured for issue 14's G-buffer (points shown only on their pixel's primary hit) and surface filter
(few-sample pixels spread over their own surface): the orbits' flicker ratio fell on most cases (rc:
thin_wall 1.39 -> 0.64, glossy_floor 3.14 -> 1.27, zoom 2.41 -> 1.08, sun_window 3.23 -> 1.56), zoom's ilv
relMSE 0.94 -> 0.041 and emissive_mesh's rc 0.91 -> 0.28; three cases rose, where the filter spreads light
across a sharp shading edge on one surface (it has no range term): sun_window (rc 0.33 -> 1.46, ilv
0.46 -> 1.51: the sunlit patch's edge on the floor), small_source (rc 0.79 -> 2.41, ilv 0.39 -> 1.66) and
crevice (rc 0.019 -> 0.035, ilv 0.020 -> 0.043). With the filter off sun_window's were rc 0.25 and ilv
0.18; a luminance edge stop (a 3:1 ratio) brought them to 0.69 and 0.62 but took the filter's gain on
Cornell Box 1 (an orbit at 33 ms, 256 x 256, relMSE 0.029 -> 0.066): not kept. A range term fitted to the
samples' variance is the open fix.

Re-measured for the sparse fill (a frame of over 30 % holes filled by the surface filter's reach,
``reconstruction.surface_fill``; background holes shown from the world): within 15 % everywhere but
emissive_mesh's orbit, rc relMSE 0.28 -> 0.32 and ilv 1.10 -> 2.38 (HDR-FLIP 0.251 -> 0.253). Its ilv
figure is one frame's outlier, there before (frame 4: 4.39 -> 11.3; the other frames within 0.01-0.4):
a few ceiling pixels beside the glowing strip where Cycles shows 0.05-0.1, at 2-3 before and 3-6.7 now
(a sparse frame's holes now take the Gaussian mean of the few bright samples on their surface, where
the old fill copied the nearest and the filter blurred the copies).

Re-measured for the surface filter's range term (``reconstruction.range_guide``: a neighbour weighs less
the farther its log-luminance lies from the pixel's for their noise). relMSE fell on most orbits:
sun_window rc 1.48 -> 0.68 and ilv 1.56 -> 0.70, small_source rc 2.39 -> 0.89 and ilv 1.64 -> 0.72,
crevice ilv 0.045 -> 0.034, fast_orbit ilv 0.073 -> 0.058, thin_wall and glossy_floor by 12-15 %,
emissive_mesh rc 0.32 -> 0.23; emissive_mesh's ilv rose, 2.38 -> 2.93 (its frame-4 outlier above). The
flicker ratio rose where the edges it keeps move with the noise: sun_window rc 1.69 -> 2.63 and ilv
1.58 -> 3.17, zoom 1.0-1.07 -> 1.31-1.34, glossy_floor ilv 1.12 -> 1.38, disocclusion ilv 0.95 -> 1.14;
emissive_mesh's ilv fell 2.00 -> 1.61.

Re-measured for the modulated threshold of the error diffusion (``dither.threshold_noise``: a random
threshold breaks the rows plain error diffusion lays at low densities) and the sparse fill's hole
guide (``reconstruction.hole_guide``: a hole takes no sample far from its surroundings' geometric
mean). Both change the samples and the random numbers of every orbit; each figure is one realization
of 6 frames of 24 x 24 (46 samples a frame), so a case moves by 10-30 % with the draw alone. Orbit relMSE
fell where the old figures held one frame's outlier: emissive_mesh ilv 2.93 -> 0.065 (its frame-4
ceiling pixels) and rc 0.23 -> 0.10, sun_window ilv 0.70 -> 0.18 and rc 0.68 -> 0.48, small_source ilv
0.72 -> 0.62. It rose on crevice (rc 0.026 -> 0.034, ilv 0.034 -> 0.040), disocclusion rc (0.024 ->
0.030) and small_source rc (0.89 -> 1.13); with the dither change alone these were 0.031, 0.030 and
1.32, so they come with the new draw of samples, not with the hole guide.
"""
from __future__ import annotations

import math
import os
import sys

import numpy as np
import pytest

if __name__ == "__main__":  # run as a script (--measure): the repository root on the path
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from benchmarks.bench.common import view_reference  # noqa: E402
from benchmarks.bench.profiles import PROFILES
from benchmarks.bench.stability import _orbit_figures, _session_frames, _settings, image_figures
from ilv_engine.blender import reference
from ilv_engine.blender.scenes import load_scene
from ilv_engine.camera import camera_path
from ilv_engine.integrator import RenderContext
from ilv_engine.methods import render
from sample_scenes import STRESS_SCENES, stress

TINY = PROFILES["tiny"]          # its rt_settings / ilv_settings (the bench's tiny mode)
F12_SIZE, F12_SPP = 32, 256      # F12: 32 x 32 against Cycles 256 spp
ORBIT_SIZE, ORBIT_SPP = 24, 64   # orbit: 24 x 24, each view against Cycles 64 spp
MAX_FRAMES = 6                   # the case's motion, cut to its first frames (at the case's speed)
HOLD_FRAMES = 2                  # then its last view held still (the refinement and refresh paths)
FRACTION = 0.2                   # share of pixels a frame recomputes (the bench's tiny profile)
ORBIT_METHODS = ("rt", "rc", "ilv")
F12_FIGURES = ("relmse", "flip", "worst_1pct", "blotch")
ORBIT_FIGURES = ("relmse_mean", "flip_mean", "flicker_ratio")
MARGIN = 1.25
# the absolute floor added to each kind of figure's bound (matters only where the measured value is near 0)
FLOORS = {"relmse": 2e-4, "flip": 0.002, "worst_1pct": 0.002, "blotch": 0.01,
          "relmse_mean": 2e-4, "flip_mean": 0.002, "flicker_ratio": 0.05}
# thin_wall: the ILV's mean over the image (the unlit room) / the reference's. Measured: F12 1.0014,
# orbit frames 0.9077-1.0061; the break above (records far too large) took the F12 to 1.103.
THIN_WALL_MEAN_RATIO = {"f12": (0.92, 1.08), "orbit": (0.8, 1.1)}

BOUNDS = {
    'stress_thin_wall': {
        'f12_rt_relmse': 0.157,  # measured 0.1252
        'f12_rt_flip': 0.333,  # measured 0.26415
        'f12_rt_worst_1pct': 7.18,  # measured 5.7385
        'f12_rt_blotch': 0.0203,  # measured 0.0081939
        'f12_ilv_relmse': 0.106,  # measured 0.084527
        'f12_ilv_flip': 0.258,  # measured 0.20457
        'f12_ilv_worst_1pct': 6.24,  # measured 4.9852
        'f12_ilv_blotch': 0.027,  # measured 0.013559
        'orbit_rt_relmse_mean': 0.151,  # measured 0.1205
        'orbit_rt_flip_mean': 0.312,  # measured 0.24781
        'orbit_rt_flicker_ratio': 5.45,  # measured 4.3138
        'orbit_rc_relmse_mean': 0.0494,  # measured 0.039347
        'orbit_rc_flip_mean': 0.262,  # measured 0.20747
        'orbit_rc_flicker_ratio': 0.873,  # measured 0.65774
        'orbit_ilv_relmse_mean': 0.0479,  # measured 0.038082
        'orbit_ilv_flip_mean': 0.26,  # measured 0.20595
        'orbit_ilv_flicker_ratio': 0.791,  # measured 0.59242
    },
    'stress_crevice': {
        'f12_rt_relmse': 0.0335,  # measured 0.026621
        'f12_rt_flip': 0.0749,  # measured 0.058272
        'f12_rt_worst_1pct': 0.982,  # measured 0.78383
        'f12_rt_blotch': 0.0174,  # measured 0.0058717
        'f12_ilv_relmse': 0.028,  # measured 0.022198
        'f12_ilv_flip': 0.0677,  # measured 0.05256
        'f12_ilv_worst_1pct': 0.95,  # measured 0.75802
        'f12_ilv_blotch': 0.0198,  # measured 0.0078023
        'orbit_rt_relmse_mean': 0.0446,  # measured 0.035493
        'orbit_rt_flip_mean': 0.0798,  # measured 0.062226
        'orbit_rt_flicker_ratio': 5.36,  # measured 4.2475
        'orbit_rc_relmse_mean': 0.0428,  # measured 0.034001
        'orbit_rc_flip_mean': 0.109,  # measured 0.085589
        'orbit_rc_flicker_ratio': 1.63,  # measured 1.2575
        'orbit_ilv_relmse_mean': 0.0501,  # measured 0.039902
        'orbit_ilv_flip_mean': 0.115,  # measured 0.090128
        'orbit_ilv_flicker_ratio': 1.54,  # measured 1.186
    },
    'stress_curvature': {
        'f12_rt_relmse': 0.0815,  # measured 0.064981
        'f12_rt_flip': 0.122,  # measured 0.095599
        'f12_rt_worst_1pct': 1.25,  # measured 0.99171
        'f12_rt_blotch': 0.0228,  # measured 0.010186
        'f12_ilv_relmse': 0.0579,  # measured 0.046122
        'f12_ilv_flip': 0.0995,  # measured 0.07792
        'f12_ilv_worst_1pct': 1.04,  # measured 0.82558
        'f12_ilv_blotch': 0.063,  # measured 0.042399
        'orbit_rt_relmse_mean': 0.116,  # measured 0.091844
        'orbit_rt_flip_mean': 0.135,  # measured 0.1057
        'orbit_rt_flicker_ratio': 3.78,  # measured 2.9816
        'orbit_rc_relmse_mean': 0.0513,  # measured 0.040874
        'orbit_rc_flip_mean': 0.114,  # measured 0.08902
        'orbit_rc_flicker_ratio': 0.55,  # measured 0.39973
        'orbit_ilv_relmse_mean': 0.0511,  # measured 0.040715
        'orbit_ilv_flip_mean': 0.122,  # measured 0.095283
        'orbit_ilv_flicker_ratio': 0.261,  # measured 0.16824
    },
    'stress_glossy_floor': {
        'f12_rt_relmse': 0.0511,  # measured 0.040708
        'f12_rt_flip': 0.139,  # measured 0.10931
        'f12_rt_worst_1pct': 0.989,  # measured 0.78895
        'f12_rt_blotch': 0.0215,  # measured 0.0091636
        'f12_ilv_relmse': 0.0467,  # measured 0.037171
        'f12_ilv_flip': 0.145,  # measured 0.11416
        'f12_ilv_worst_1pct': 0.961,  # measured 0.76658
        'f12_ilv_blotch': 0.024,  # measured 0.011195
        'orbit_rt_relmse_mean': 0.0647,  # measured 0.051531
        'orbit_rt_flip_mean': 0.167,  # measured 0.13137
        'orbit_rt_flicker_ratio': 10.5,  # measured 8.3155
        'orbit_rc_relmse_mean': 0.0185,  # measured 0.014604
        'orbit_rc_flip_mean': 0.15,  # measured 0.11785
        'orbit_rc_flicker_ratio': 1.69,  # measured 1.3095
        'orbit_ilv_relmse_mean': 0.0196,  # measured 0.015441
        'orbit_ilv_flip_mean': 0.154,  # measured 0.12089
        'orbit_ilv_flicker_ratio': 1.8,  # measured 1.3922
    },
    'stress_disocclusion': {
        'f12_rt_relmse': 0.0748,  # measured 0.059638
        'f12_rt_flip': 0.119,  # measured 0.093486
        'f12_rt_worst_1pct': 2.68,  # measured 2.1372
        'f12_rt_blotch': 0.0254,  # measured 0.012273
        'f12_ilv_relmse': 0.0675,  # measured 0.053776
        'f12_ilv_flip': 0.115,  # measured 0.090175
        'f12_ilv_worst_1pct': 2.6,  # measured 2.074
        'f12_ilv_blotch': 0.0337,  # measured 0.018935
        'orbit_rt_relmse_mean': 0.0883,  # measured 0.070415
        'orbit_rt_flip_mean': 0.132,  # measured 0.10358
        'orbit_rt_flicker_ratio': 4.93,  # measured 3.9019
        'orbit_rc_relmse_mean': 0.0384,  # measured 0.030497
        'orbit_rc_flip_mean': 0.125,  # measured 0.09794
        'orbit_rc_flicker_ratio': 1.17,  # measured 0.89247
        'orbit_ilv_relmse_mean': 0.0383,  # measured 0.030451
        'orbit_ilv_flip_mean': 0.139,  # measured 0.10913
        'orbit_ilv_flicker_ratio': 1.48,  # measured 1.1384
    },
    'stress_fast_orbit': {
        'f12_rt_relmse': 0.111,  # measured 0.088044
        'f12_rt_flip': 0.173,  # measured 0.13628
        'f12_rt_worst_1pct': 4.12,  # measured 3.2927
        'f12_rt_blotch': 0.022,  # measured 0.0095928
        'f12_ilv_relmse': 0.104,  # measured 0.082519
        'f12_ilv_flip': 0.167,  # measured 0.13141
        'f12_ilv_worst_1pct': 3.99,  # measured 3.1893
        'f12_ilv_blotch': 0.0266,  # measured 0.013266
        'orbit_rt_relmse_mean': 0.111,  # measured 0.08825
        'orbit_rt_flip_mean': 0.191,  # measured 0.15114
        'orbit_rt_flicker_ratio': 6.03,  # measured 4.7823
        'orbit_rc_relmse_mean': 0.0646,  # measured 0.051469
        'orbit_rc_flip_mean': 0.173,  # measured 0.13642
        'orbit_rc_flicker_ratio': 1.56,  # measured 1.2022
        'orbit_ilv_relmse_mean': 0.0678,  # measured 0.054024
        'orbit_ilv_flip_mean': 0.19,  # measured 0.15008
        'orbit_ilv_flicker_ratio': 1.38,  # measured 1.0584
    },
    'stress_zoom': {
        'f12_rt_relmse': 0.188,  # measured 0.15007
        'f12_rt_flip': 0.245,  # measured 0.19389
        'f12_rt_worst_1pct': 4.89,  # measured 3.9096
        'f12_rt_blotch': 0.0341,  # measured 0.01921
        'f12_ilv_relmse': 0.16,  # measured 0.12781
        'f12_ilv_flip': 0.246,  # measured 0.19442
        'f12_ilv_worst_1pct': 3.19,  # measured 2.549
        'f12_ilv_blotch': 0.0368,  # measured 0.021394
        'orbit_rt_relmse_mean': 0.296,  # measured 0.23592
        'orbit_rt_flip_mean': 0.259,  # measured 0.20536
        'orbit_rt_flicker_ratio': 7.44,  # measured 5.9077
        'orbit_rc_relmse_mean': 0.053,  # measured 0.042205
        'orbit_rc_flip_mean': 0.209,  # measured 0.16484
        'orbit_rc_flicker_ratio': 1.89,  # measured 1.4652
        'orbit_ilv_relmse_mean': 0.0569,  # measured 0.045301
        'orbit_ilv_flip_mean': 0.211,  # measured 0.16711
        'orbit_ilv_flicker_ratio': 1.71,  # measured 1.323
    },
    'stress_small_source': {
        'f12_rt_relmse': 1.88,  # measured 1.4999
        'f12_rt_flip': 0.945,  # measured 0.7543
        'f12_rt_worst_1pct': 59.7,  # measured 47.757
        'f12_rt_blotch': 0.0332,  # measured 0.018549
        'f12_ilv_relmse': 0.532,  # measured 0.42475
        'f12_ilv_flip': 0.738,  # measured 0.58805
        'f12_ilv_worst_1pct': 17.7,  # measured 14.088
        'f12_ilv_blotch': 0.178,  # measured 0.13427
        'orbit_rt_relmse_mean': 2.16,  # measured 1.7264
        'orbit_rt_flip_mean': 0.696,  # measured 0.55498
        'orbit_rt_flicker_ratio': 4.8,  # measured 3.7934
        'orbit_rc_relmse_mean': 1.42,  # measured 1.1288
        'orbit_rc_flip_mean': 1.08,  # measured 0.85446
        'orbit_rc_flicker_ratio': 2.86,  # measured 2.246
        'orbit_ilv_relmse_mean': 0.772,  # measured 0.61722
        'orbit_ilv_flip_mean': 1.11,  # measured 0.8789
        'orbit_ilv_flicker_ratio': 2.14,  # measured 1.666
    },
    'stress_emissive_mesh': {
        'f12_rt_relmse': 0.167,  # measured 0.13289
        'f12_rt_flip': 0.305,  # measured 0.24198
        'f12_rt_worst_1pct': 5.79,  # measured 4.6292
        'f12_rt_blotch': 0.0469,  # measured 0.029502
        'f12_ilv_relmse': 0.124,  # measured 0.098734
        'f12_ilv_flip': 0.274,  # measured 0.21682
        'f12_ilv_worst_1pct': 5.82,  # measured 4.6476
        'f12_ilv_blotch': 0.0649,  # measured 0.043887
        'orbit_rt_relmse_mean': 0.292,  # measured 0.23288
        'orbit_rt_flip_mean': 0.325,  # measured 0.25764
        'orbit_rt_flicker_ratio': 11.9,  # measured 9.4302
        'orbit_rc_relmse_mean': 0.126,  # measured 0.10017
        'orbit_rc_flip_mean': 0.263,  # measured 0.20821
        'orbit_rc_flicker_ratio': 1.98,  # measured 1.5418
        'orbit_ilv_relmse_mean': 0.082,  # measured 0.06536
        'orbit_ilv_flip_mean': 0.303,  # measured 0.24062
        'orbit_ilv_flicker_ratio': 1.87,  # measured 1.4531
    },
    'stress_sun_window': {
        'f12_rt_relmse': 0.331,  # measured 0.26447
        'f12_rt_flip': 0.488,  # measured 0.38814
        'f12_rt_worst_1pct': 18.8,  # measured 15.029
        'f12_rt_blotch': 0.021,  # measured 0.008742
        'f12_ilv_relmse': 0.245,  # measured 0.19578
        'f12_ilv_flip': 0.316,  # measured 0.25107
        'f12_ilv_worst_1pct': 18.8,  # measured 14.99
        'f12_ilv_blotch': 0.0251,  # measured 0.012006
        'orbit_rt_relmse_mean': 0.752,  # measured 0.60103
        'orbit_rt_flip_mean': 0.47,  # measured 0.37436
        'orbit_rt_flicker_ratio': 7.47,  # measured 5.93
        'orbit_rc_relmse_mean': 0.604,  # measured 0.48297
        'orbit_rc_flip_mean': 0.486,  # measured 0.38684
        'orbit_rc_flicker_ratio': 3.32,  # measured 2.6111
        'orbit_ilv_relmse_mean': 0.221,  # measured 0.17659
        'orbit_ilv_flip_mean': 0.42,  # measured 0.33416
        'orbit_ilv_flicker_ratio': 3.92,  # measured 3.092
    },
}


def bound_of(figure, measured):
    """The bound of one measured figure (rounded up to 3 significant digits)."""
    kind = figure.split("_", 2)[2]
    b = MARGIN * measured + FLOORS[kind]
    digits = 2 - int(math.floor(math.log10(abs(b))))
    return math.ceil(b * 10 ** digits) / 10 ** digits


# --------------------------------------------------------------------------- measurement

def _export():
    import bpy  # noqa: PLC0415

    from ilv_engine.blender.export import export_scene  # noqa: PLC0415

    model = export_scene(bpy.context.evaluated_depsgraph_get())
    assert model.camera is not None, "a stress scene without a camera"
    return model


def measure_case(name, tmp):
    """One case's images and figures: {"f12": {method: {"image", figures...}}, "orbit": {method:
    {"images", figures...}}, "figures": {figure: value}} (the bounded figures, flat)."""
    st, ilv = _settings(TINY, rt={"threads": 1})
    ref, _ = reference.cached_reference(name, (F12_SIZE, F12_SIZE), F12_SPP, load_scene)
    load_scene(name, (F12_SIZE, F12_SIZE))
    model = _export()
    f12 = {}
    for method in ("rt", "ilv"):
        result, _ = render(RenderContext.build(model), model.camera, st, method, ilv_settings=ilv)
        image = np.array(result.combined, np.float32, copy=True)
        f12[method] = {"image": image, **image_figures(image, ref)}
    f12["reference"] = {"image": ref}

    scene = load_scene(name, (ORBIT_SIZE, ORBIT_SIZE))
    model = _export()
    path = camera_path(model.camera, model, stress.motion_of(name))[:MAX_FRAMES]
    cams = path + [path[-1]] * HOLD_FRAMES  # the same Camera object: the session sees a still view
    refs = [view_reference(name, scene, cam, ORBIT_SPP, tmp)[0] for cam in path]
    refs += [refs[-1]] * HOLD_FRAMES
    tracer = RenderContext.build(model).tracer
    orbit = {}
    for method in ORBIT_METHODS:
        images, pts = _session_frames(model, cams, method, st, ilv, FRACTION)
        orbit[method] = {"images": images, **_orbit_figures(images, pts, refs, cams, len(path), tracer)}
    orbit["reference"] = {"images": refs}

    figures = {f"f12_{m}_{k}": f12[m][k] for m in ("rt", "ilv") for k in F12_FIGURES}
    figures.update({f"orbit_{m}_{k}": orbit[m][k] for m in ORBIT_METHODS for k in ORBIT_FIGURES})
    return {"f12": f12, "orbit": orbit, "figures": figures}


# --------------------------------------------------------------------------- tests

@pytest.fixture(scope="module")
def reference_dir(tmp_path_factory):
    """A fresh reference cache for this module (the file renders its own references)."""
    import bpy

    tmp = tmp_path_factory.mktemp("stability")
    saved = reference.CACHE
    reference.CACHE = str(tmp / "references")
    os.makedirs(reference.CACHE)
    yield tmp
    _MEASURED.clear()
    reference.CACHE = saved
    bpy.ops.wm.read_factory_settings(use_empty=True)


_MEASURED = {}  # name -> measure_case's figures, once per module (the references' cache lives as long)


def _measured(name, reference_dir):
    if name not in _MEASURED:
        _MEASURED[name] = measure_case(name, str(reference_dir))
    return _MEASURED[name]


@pytest.fixture(scope="module", params=STRESS_SCENES)
def case(request, reference_dir):
    return request.param, _measured(request.param, reference_dir)


def _images(measured):
    for method, entry in measured["f12"].items():
        yield f"f12 {method}", entry["image"]
    for method, entry in measured["orbit"].items():
        for k, image in enumerate(entry["images"]):
            yield f"orbit {method} frame {k}", image


def test_every_image_is_finite_and_not_negative(case):
    name, measured = case
    bad = []
    for label, image in _images(measured):
        image = np.asarray(image)
        if not np.isfinite(image).all():
            bad.append(f"{label}: {int((~np.isfinite(image)).any(axis=-1).sum())} pixels NaN or Inf")
        elif image.min() < 0.0:
            bad.append(f"{label}: min {float(image.min()):.3g} < 0")
    assert not bad, f"{name}: " + "; ".join(bad)


def _check_bounds(name, measured, prefix):
    assert name in BOUNDS, f"no bounds for {name}: run tests/blender/test_stability.py --measure"
    bounds = {k: v for k, v in BOUNDS[name].items() if k.startswith(prefix)}
    assert bounds, f"{name}: no {prefix} bounds"
    over = []
    for figure, bound in bounds.items():
        value = measured["figures"][figure]
        if value is None or not math.isfinite(value) or value > bound:
            over.append(f"{figure} {value!r} > {bound}")
    assert not over, f"{name}: " + "; ".join(over)


def test_f12_within_bounds(case):
    """F12 rt and ilv: relMSE, HDR-FLIP, worst 1 % of pixels and blotch share."""
    _check_bounds(*case, "f12_")


def test_orbit_within_bounds(case):
    """Orbit rt, rc and ilv: mean relMSE and HDR-FLIP over the motion, and flicker / the reference orbit's."""
    _check_bounds(*case, "orbit_")


def test_measurement_is_deterministic(reference_dir):
    """The bounds are tight because one thread makes the same image every time: the ILV F12 again."""
    name = "stress_thin_wall"
    measured = _measured(name, reference_dir)
    st, ilv = _settings(TINY, rt={"threads": 1})
    load_scene(name, (F12_SIZE, F12_SIZE))
    model = _export()
    result, _ = render(RenderContext.build(model), model.camera, st, "ilv", ilv_settings=ilv)
    assert np.array_equal(result.combined, measured["f12"]["ilv"]["image"])


def test_thin_wall_does_not_leak(reference_dir):
    """The unlit room (the whole image) is no brighter or darker than Cycles' beyond a stated ratio,
    in the F12 and in every orbit frame of the ilv: a leak through the wall brightens it."""
    measured = _measured("stress_thin_wall", reference_dir)
    lo, hi = THIN_WALL_MEAN_RATIO["f12"]
    ratio = measured["f12"]["ilv"]["mean_ratio"]
    assert lo <= ratio <= hi, f"F12 ilv mean / reference mean {ratio:.4f} outside {(lo, hi)}"
    lo, hi = THIN_WALL_MEAN_RATIO["orbit"]
    outside = [(p["frame"], round(p["mean_ratio"], 4)) for p in measured["orbit"]["ilv"]["frames"]
               if not lo <= p["mean_ratio"] <= hi]
    assert not outside, f"orbit ilv (frame, mean / reference mean) outside {(lo, hi)}: {outside}"


# --------------------------------------------------------------------------- --measure

def _print_measurements(runs):
    first = runs[0]
    figures = list(next(iter(first.values())).keys())
    print("case".ljust(22) + " ".join(f.replace("orbit_", "o_").replace("f12_", "").rjust(15) for f in figures))
    for name, fig in first.items():
        print(name.ljust(22) + " ".join(f"{fig[f]:15.5g}" if fig[f] is not None else "None".rjust(15)
                                        for f in figures))
    for k, run in enumerate(runs[1:], 2):
        diff = {(n, f): (first[n][f], run[n][f]) for n in first for f in figures if first[n][f] != run[n][f]}
        print(f"run {k}: " + ("the same figures" if not diff else f"{len(diff)} figures differ: {diff}"))
    print("\nBOUNDS = {")
    for name, fig in first.items():
        print(f"    {name!r}: {{")
        for f in figures:
            print(f"        {f!r}: {bound_of(f, fig[f])},  # measured {fig[f]:.5g}")
        print("    },")
    print("}")


def main(argv=None):
    import argparse  # noqa: PLC0415
    import tempfile  # noqa: PLC0415

    ap = argparse.ArgumentParser(description="Measure the stability figures and print the BOUNDS to paste.")
    ap.add_argument("--measure", action="store_true", required=True)
    ap.add_argument("--cases", nargs="+", default=list(STRESS_SCENES))
    ap.add_argument("--repeat", type=int, default=1, help="measure this many times and compare")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        reference.CACHE = os.path.join(tmp, "references")
        os.makedirs(reference.CACHE)
        runs, leak = [], None
        for _ in range(args.repeat):
            run = {}
            for name in args.cases:
                measured = measure_case(name, tmp)
                run[name] = measured["figures"]
                if name == "stress_thin_wall":
                    leak = (measured["f12"]["ilv"]["mean_ratio"],
                            [p["mean_ratio"] for p in measured["orbit"]["ilv"]["frames"]])
            runs.append(run)
    _print_measurements(runs)
    if leak:
        print(f"\nthin_wall ilv mean / reference mean: F12 {leak[0]:.4f}, orbit frames "
              f"{min(leak[1]):.4f}-{max(leak[1]):.4f} (THIN_WALL_MEAN_RATIO = {THIN_WALL_MEAN_RATIO})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
