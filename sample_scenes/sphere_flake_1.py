"""Scene C of the paper (section 5): Sphere Flake level 1 (10 glass spheres)
in a room with an area light; see sphere_flake.py.

Run as a script to write a .blend:
    python sample_scenes/sphere_flake_1.py OUT.blend
    blender -b --python sample_scenes/sphere_flake_1.py -- OUT.blend
"""
import os
import sys

try:
    if not __package__:
        raise ImportError
    from . import common, sphere_flake
except ImportError:
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from sample_scenes import common, sphere_flake

LEVEL = 1


def build(resolution=(512, 512), **kwargs):
    """Build the scene (the file is reset first) and return it."""
    return sphere_flake.build(level=LEVEL, resolution=resolution, **kwargs)


if __name__ == "__main__":
    common.main(build, description=__doc__)
