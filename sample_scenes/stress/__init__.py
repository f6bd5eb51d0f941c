"""Stress scenes (issue 16): small rooms built where the paper's methods fail, one failure each.

Each case is a builder module like the paper scenes' (``build(resolution=...)`` resets the file and
returns the bpy Scene; ``python sample_scenes/stress/thin_wall.py OUT.blend`` writes it) and an entry
of :data:`CASES` here: the failure it provokes and the camera motion its orbit runs
(``ilv_engine.camera.camera_path``). This file imports no bpy, so the bench and the tests read the
cases without building them.

Sample-scene names (``sample_scenes.SCENES``) are ``stress_<case>``: ``python -m ilv_engine render
stress_thin_wall`` and ``python -m benchmarks.bench --parts stability`` take them.
"""

# the motion every case orbits with unless it names its own (the paper's orbit: 20 degrees, here in 12 frames)
DEFAULT_MOTION = {"kind": "orbit", "degrees": 20.0, "frames": 12}

# case -> what it provokes (the failure mode, named as the irradiance-cache and render-cache
# literature names it) and its camera motion
CASES = {
    "thin_wall": {"failure": "light leaking through a 2 cm wall between a lit and an unlit room (doorway between them)",
                  "motion": DEFAULT_MOTION},
    "crevice": {"failure": "blotches and dark or bright seams in a tight corner and a narrow crevice",
                "motion": DEFAULT_MOTION},
    "curvature": {"failure": "high curvature: many small spheres and a creased mesh (records too large for the surface)",
                  "motion": DEFAULT_MOTION},
    "glossy_floor": {"failure": "a glossy floor's reflections, which move with the eye (view-dependent records)",
                     "motion": DEFAULT_MOTION},
    "disocclusion": {"failure": "disocclusion: an occluder in front of a detailed background, revealed by the orbit",
                     "motion": {"kind": "orbit", "degrees": 30.0, "frames": 12}},
    "fast_orbit": {"failure": "fast motion: 90 degrees in 10 frames (few points survive reprojection)",
                   "motion": {"kind": "orbit", "degrees": 90.0, "frames": 10}},
    "zoom": {"failure": "zoom: 2x magnification in 10 frames (points spread apart, records too coarse for the new pixels)",
             "motion": {"kind": "zoom", "magnification": 2.0, "frames": 10}},
    "small_source": {"failure": "a small bright indirect source: a spot lights a small patch that lights the room",
                     "motion": DEFAULT_MOTION},
    "emissive_mesh": {"failure": "an emissive mesh as the only light (no lamp)",
                      "motion": DEFAULT_MOTION},
    "sun_window": {"failure": "sunlight through a window into a dark room (a small bright patch lights the room)",
                   "motion": DEFAULT_MOTION},
}
PREFIX = "stress_"
NAMES = tuple(PREFIX + case for case in CASES)  # their sample-scene names


def case_of(name):
    """The case of a sample-scene name (``stress_thin_wall`` -> ``thin_wall``), None for other scenes."""
    case = name[len(PREFIX):] if name.startswith(PREFIX) else None
    return case if case in CASES else None


def motion_of(name):
    """The camera motion of a scene's orbit: its case's, else :data:`DEFAULT_MOTION` (any other scene)."""
    case = case_of(name)
    return dict(CASES[case]["motion"] if case else DEFAULT_MOTION)
