"""Sample scenes of the paper (section 5) and three user scenes (textures, normal and bump maps,
alpha cut-outs, HDRI worlds), as builder scripts that run in every supported Blender (4.2-5.0):
build the .blend with the Blender that will read it.

    from sample_scenes import build
    scene = build("cornell_box_1", resolution=(512, 512))

or, from a shell, ``python sample_scenes/cornell_box_1.py OUT.blend`` (bpy
module) or ``blender -b --python sample_scenes/cornell_box_1.py -- OUT.blend``.
"""
import importlib
import os

from . import stress as _stress

# scene name -> builder module, relative to this package (a file of the same
# name with .py in this folder; see module_file()).
SCENES = {
    "cornell_box_1": ".cornell_box_1",  # scene A: two diffuse blocks, spherical light
    "cornell_box_2": ".cornell_box_2",  # scene B: the tall block in glass
    "sphere_flake_1": ".sphere_flake_1",  # scene C: 10 glass spheres, room, area light
    "sphere_flake_3": ".sphere_flake_3",  # scene D: 820 glass spheres
    "textured_interior": ".textured_interior",  # textured room, HDRI through a window, area light
    "product_shot": ".product_shot",  # metal, glass and rubber on a gradient backdrop, studio HDRI
    "foliage": ".foliage",  # alpha cut-out leaves on branches over textured ground, sun and sky
}
# the stress scenes (issue 16: one failure mode each, see stress/__init__.py): stress_<case> -> .stress.<case>
SCENES.update({_stress.PREFIX + case: ".stress." + case for case in _stress.CASES})
# the paper's scenes (its figures and tables, the benchmark) and the user scenes (textured, not in the paper)
PAPER_SCENES = ("cornell_box_1", "cornell_box_2", "sphere_flake_1", "sphere_flake_3")
USER_SCENES = ("textured_interior", "product_shot", "foliage")
STRESS_SCENES = _stress.NAMES


def load(name):
    """The builder module of a scene."""
    if name not in SCENES:
        raise KeyError(f"unknown sample scene {name!r}; known: {', '.join(SCENES)}")
    return importlib.import_module(SCENES[name], __name__)


def module_file(name):
    """Path of a scene's builder script (to run it with ``blender --python``)."""
    if name not in SCENES:
        raise KeyError(f"unknown sample scene {name!r}; known: {', '.join(SCENES)}")
    return os.path.join(os.path.dirname(os.path.abspath(__file__)), *SCENES[name].lstrip(".").split(".")) + ".py"


def build(name, resolution=(512, 512), **kwargs):
    """Reset the Blender file, build the named scene and return its bpy Scene."""
    return load(name).build(resolution=resolution, **kwargs)
