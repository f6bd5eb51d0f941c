"""Tests that run inside headless Blender (the bpy module): the ``addon`` and ``factory`` fixtures are in
``tests/conftest.py``, shared with ``tests/faults``."""
