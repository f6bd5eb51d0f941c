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


def set_multilayer_exr(image_settings):
    """Make a render output a multilayer OpenEXR (5.0 moved it to ``media_type``)."""
    if hasattr(image_settings, "media_type"):
        image_settings.media_type = "MULTI_LAYER_IMAGE"
    image_settings.file_format = "OPEN_EXR_MULTILAYER"
    image_settings.color_depth = "32"
    image_settings.exr_codec = "ZIP"
