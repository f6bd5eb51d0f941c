"""Differences between the Blender versions the extension supports (4.2 .. 5.x), in one place."""
from __future__ import annotations

# Blender 5.0 renamed the standard render passes ("DiffDir" -> "Diffuse Direct", ...).
_PASS_NAMES_4 = {
    "Emission": "Emit",
    "Environment": "Env",
    "Diffuse Direct": "DiffDir",
    "Diffuse Indirect": "DiffInd",
    "Glossy Indirect": "GlossInd",
    "Transmission Indirect": "TransInd",
}


def blender_version():
    try:
        import bpy  # noqa: PLC0415

        return tuple(bpy.app.version)
    except ImportError:
        return (5, 0, 0)


def pass_name(name, version=None):
    """Blender's name of a standard pass in this version (the core uses the 5.0 names)."""
    version = version or blender_version()
    if version < (5, 0, 0):
        return _PASS_NAMES_4.get(name, name)
    return name
