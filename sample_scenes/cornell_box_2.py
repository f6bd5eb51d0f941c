"""Scene B of the paper (section 5): Cornell Box 2, Cornell Box 1 with the tall
block made of glass (Principled: transmission 1, roughness 0, IOR 1.5).

Run as a script to write a .blend:
    python sample_scenes/cornell_box_2.py OUT.blend
    blender -b --python sample_scenes/cornell_box_2.py -- OUT.blend
"""
import os
import sys

try:
    if not __package__:
        raise ImportError
    from . import common, cornell_box_1
except ImportError:
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from sample_scenes import common, cornell_box_1


def build(resolution=(512, 512), light_power=None):
    """Build the scene (the file is reset first) and return it."""
    return cornell_box_1.build(resolution=resolution, tall_block_glass=True, light_power=light_power)


if __name__ == "__main__":
    common.main(build, description=__doc__)
