"""Fixtures for tests that run inside headless Blender (the bpy module)."""
import importlib.util
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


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
