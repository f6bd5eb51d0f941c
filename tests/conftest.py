"""Shared pytest fixtures.

Tests under ``tests/core`` drive the engine core with plain numpy; tests under
``tests/blender`` run inside headless Blender (the ``bpy`` module) and start each
test from Blender's factory state, as mitsuba-blender's runner does.
"""
import os
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


@pytest.fixture
def factory():
    """A clean, empty Blender file for one test; returns the bpy module."""
    import bpy  # a hard dependency: the set-up installs it, no skip

    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield bpy
    bpy.ops.wm.read_factory_settings(use_empty=True)
