"""Shared pytest fixtures (``addon``: the extension registered once, for every folder that needs it).

Tests under ``tests/core`` drive the engine core with plain numpy; tests under
``tests/blender`` run inside headless Blender (the ``bpy`` module) and start each
test from Blender's factory state, as mitsuba-blender's runner does.
"""
import importlib.util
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


@pytest.fixture(scope="session")
def addon():
    """The extension imported as a package from the repository root and registered once."""
    import bpy  # noqa: F401

    name = "ilv_preview_under_test"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, os.path.join(ROOT, "__init__.py"),
                                                      submodule_search_locations=[ROOT])
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        module.register()
    yield sys.modules[name]
    # unregister before the interpreter exits: bpy 4.2 crashes at exit (SIGSEGV) with the engine's
    # classes still registered
    sys.modules[name].unregister()
