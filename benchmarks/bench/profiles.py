"""What each mode of the bench runs: the scenes, and each part's sizes, ladders and sample counts.

``full`` is the default; ``quick`` (``--quick``) finishes in a few minutes on 2 cores; ``tiny``
(the hidden ``--tiny``, or ILV_BENCH_TINY=1) is the test suite's size. The JSON's ``settings``
hold the profile that ran (after the command-line overrides).
"""
from sample_scenes import PAPER_SCENES, STRESS_SCENES, USER_SCENES

# the sample-scene names --scenes accepts (every part also takes a .blend or a builder .py); the profiles run
# the paper's by default, the stability part the stress scenes
ALL_SCENES = PAPER_SCENES + USER_SCENES + STRESS_SCENES
PARTS = ("f12", "orbit", "table1", "scaling", "faults", "stability", "viewport")
# ``faults`` (long runs, GBs of memory), ``stability`` (the stress cases, an hour) and ``viewport`` (issue 14's
# equal-time viewport benchmark: hours at 1280 x 800 with 1024 spp references) only when asked
DEFAULT_PARTS = ("f12", "orbit", "table1", "scaling")
# the stability part's mitigations (stability.MITIGATIONS), each toggled against the defaults
_MITIGATIONS = ["neighbour_clamping", "clamp_extrapolation", "leak_guard", "screen_spacing", "refresh",
                "priority_edges", "priority_change"]
SCHEMA = 1
# issue 14's viewport part (``viewport.py``): orbits of 20 degrees in 40 frames (``frames``: how many of them
# run, at the orbit's speed), errors at every ``reference_every``-th frame and the last, ``still_s`` seconds of
# the stopped view; ``memory``: the session's growth at 1280 x 800 in a child process (``scaling``)
_VIEWPORT_ORBIT = {"orbit_frames": 40, "degrees": 20.0, "reference_every": 4, "timing_repeats": 2}

# RT ladder: 16 pixel samples, 4 light samples, hemisphere cells M x N (shared by a pixel's samples).
_RT_COMMON = {"pixel_samples": 16, "light_samples": 4}
# ILV ladder: (label, render settings, ILV cache settings).
_ILV_LADDER = [
    ("16x32 4spp", {"pixel_samples": 4, "light_samples": 4}, {"gather_m": 16, "gather_n": 32}),
    ("32x64 8spp", {"pixel_samples": 8, "light_samples": 8}, {"gather_m": 32, "gather_n": 64}),
    ("48x96 16spp", {"pixel_samples": 16, "light_samples": 16}, {"gather_m": 48, "gather_n": 96}),
    ("64x128 16spp r2", {"pixel_samples": 16, "light_samples": 16},
     {"gather_m": 64, "gather_n": 128, "min_radius_pixels": 2.0}),
]

PROFILES = {
    "full": {
        "scenes": list(PAPER_SCENES),
        "f12": {"resolution": 256, "reference_samples": 2048,
                "rt": {"common": _RT_COMMON, "gathers": [[4, 8], [8, 16], [16, 32], [32, 32], [32, 64]]},
                "ilv": _ILV_LADDER,
                "cycles_samples": [1, 4, 16, 64, 256, 1024], "cycles_seed": 1},
        "orbit": {"resolution": 256, "frames": 40, "degrees": 20.0, "fraction": 0.08,
                  "reference_every": 8, "reference_samples": 1024, "rt_all_frames": False},
        "scaling": {"scene": "cornell_box_1", "resolutions": [256, 512, 768, 1024], "next_frames": 2,
                    "degrees_per_frame": 0.5,
                    "levels": [1, 2, 3, 4, 5], "level_resolution": 128,
                    "records": {"diffuse": [1000, 10000, 100000, 1000000], "glossy": [1000, 10000, 100000],
                                "directions": 100, "queries": 100000},
                    "textures": {"size": 2048, "lookups": 1000000},
                    "caustics": {"scene": "sphere_flake_1", "resolution": 64,
                                 "photons": [65536, 262144, 1048576, 4194304]}},
        # issue 19's long runs: a sphereflake of 4,989,568 triangles (7381 spheres of 676) with its own settings
        "faults": {"big_f12": {"level": 4, "segments": 26, "rings": 14, "resolution": 64},
                   "random_views": {"scene": "cornell_box_1", "count": 1000, "max_size": 128, "fraction": 0.08,
                                    "methods": ["ilv", "rc"]},
                   "resize_storm": {"scene": "cornell_box_1", "count": 60, "max_size": 1920, "uhd_every": 20,
                                    "passes": 2, "fraction": 0.08, "methods": ["ilv"]}},
        # issue 16's stress cases; frames None: the case's own motion (sample_scenes.stress.CASES), then
        # hold_frames still frames of its last view
        "stability": {"scenes": list(STRESS_SCENES), "f12_resolution": 128, "f12_reference_samples": 1024,
                      "orbit_resolution": 96, "orbit_reference_samples": 256, "fraction": 0.08, "frames": None,
                      "hold_frames": 6, "mitigations": list(_MITIGATIONS), "cycles_seed": 1},
        "viewport": {**_VIEWPORT_ORBIT, "scenes": list(PAPER_SCENES), "resolutions": [[512, 512], [1280, 800]],
                     "budgets_ms": [33, 100, 250], "frames": 40, "reference_samples": 1024, "still_s": 10.0,
                     "memory": {"resolution": [1280, 800], "budget_ms": 100, "frames": 40, "still_frames": 20}},
    },
    "quick": {
        "scenes": list(PAPER_SCENES),
        "f12": {"resolution": 48, "reference_samples": 1024,
                "rt": {"common": _RT_COMMON, "gathers": [[4, 8], [8, 16], [16, 32]]},
                "ilv": _ILV_LADDER[:2],
                "cycles_samples": [1, 4, 16, 64, 256], "cycles_seed": 1},
        "orbit": {"resolution": 48, "frames": 8, "degrees": 3.5, "fraction": 0.08,
                  "reference_every": 4, "reference_samples": 256, "rt_all_frames": False},
        "scaling": {"scene": "cornell_box_1", "resolutions": [128, 256], "next_frames": 2,
                    "degrees_per_frame": 0.5,
                    "levels": [1, 2, 3, 4], "level_resolution": 32,
                    "records": {"diffuse": [1000, 10000, 100000], "glossy": [1000, 10000],
                                "directions": 10, "queries": 20000},
                    "textures": {"size": 2048, "lookups": 1000000},
                    "caustics": {"scene": "sphere_flake_1", "resolution": 48, "photons": [65536, 262144, 1048576]}},
        "faults": {"big_f12": {"level": 3, "resolution": 48},
                   "random_views": {"scene": "cornell_box_1", "count": 300, "max_size": 64, "fraction": 0.08,
                                    "methods": ["ilv"]},
                   "resize_storm": {"scene": "cornell_box_1", "count": 30, "max_size": 960, "uhd_every": 30,
                                    "passes": 2, "fraction": 0.08, "methods": ["ilv"]}},
        "stability": {"scenes": list(STRESS_SCENES), "f12_resolution": 64, "f12_reference_samples": 1024,
                      "orbit_resolution": 48, "orbit_reference_samples": 256, "fraction": 0.08, "frames": None,
                      "hold_frames": 4, "mitigations": list(_MITIGATIONS), "cycles_seed": 1},
        # the CI smoke test (tests/blender/test_bench_viewport.py)
        "viewport": {**_VIEWPORT_ORBIT, "scenes": ["cornell_box_1"], "resolutions": [[256, 256]], "budgets_ms": [100],
                     "frames": 12, "reference_samples": 64, "still_s": 3.0,
                     "memory": {"resolution": [1280, 800], "budget_ms": 100, "frames": 12, "still_frames": 8}},
    },
    "tiny": {
        "scenes": ["cornell_box_1"],
        "f12": {"resolution": 24, "reference_samples": 64,
                "rt": {"common": {"pixel_samples": 4, "light_samples": 2}, "gathers": [[2, 4], [4, 8]]},
                "ilv": [("8x16 2spp", {"pixel_samples": 2, "light_samples": 2}, {"gather_m": 8, "gather_n": 16})],
                "cycles_samples": [1, 4], "cycles_seed": 1},
        "orbit": {"resolution": 24, "frames": 5, "degrees": 2.0, "fraction": 0.2,
                  "reference_every": 3, "reference_samples": 32, "rt_all_frames": False},
        "scaling": {"scene": "cornell_box_1", "resolutions": [16, 32], "next_frames": 1,
                    "degrees_per_frame": 0.5,
                    "levels": [1, 2], "level_resolution": 16,
                    "records": {"diffuse": [500, 2000], "glossy": [500], "directions": 4, "queries": 1000},
                    "textures": {"size": 256, "lookups": 20000},
                    "caustics": {"scene": "cornell_box_2", "resolution": 16, "photons": [16384]}},
        "faults": {"big_f12": {"level": 1, "resolution": 16,
                               "settings": {"pixel_samples": 2, "light_samples": 1, "gather_m": 4, "gather_n": 8}},
                   "random_views": {"scene": "cornell_box_1", "count": 20, "max_size": 16, "fraction": 0.2,
                                    "methods": ["ilv"]},
                   "resize_storm": {"scene": "cornell_box_1", "count": 6, "max_size": 64, "uhd_every": 0,
                                    "passes": 2, "fraction": 0.2, "methods": ["ilv"]}},
        # two cases, one of each motion kind (orbit, zoom), the motion cut to its first 4 frames
        "stability": {"scenes": ["stress_thin_wall", "stress_zoom"], "f12_resolution": 24,
                      "f12_reference_samples": 32, "orbit_resolution": 16, "orbit_reference_samples": 16,
                      "fraction": 0.2, "frames": 4, "hold_frames": 2, "mitigations": list(_MITIGATIONS),
                      "cycles_seed": 1},
        "viewport": {**_VIEWPORT_ORBIT, "scenes": ["cornell_box_1"], "resolutions": [[32, 24]], "budgets_ms": [50],
                     "frames": 5, "reference_every": 2, "reference_samples": 16, "still_s": 1.0, "timing_repeats": 1,
                     "memory": {"resolution": [64, 40], "budget_ms": 50, "frames": 3, "still_frames": 2}},
        "rt_settings": {"pixel_samples": 1, "gather_m": 4, "gather_n": 8, "light_samples": 1},
        "ilv_settings": {"gather_m": 8, "gather_n": 16},
    },
}
