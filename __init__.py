"""ILV Preview: interactive global illumination for Blender (5D indirect light vectors + render cache).

Registration only; the engine lives in ``ilv_engine/`` (its Blender glue in ``ilv_engine/blender/``).
"""

_registered = []


def register():
    from .ilv_engine import blender  # noqa: PLC0415
    from . import operators  # noqa: PLC0415

    blender.register(__package__)
    _registered.append(blender)
    operators.register()
    _registered.append(operators)


def unregister():
    while _registered:
        _registered.pop().unregister()
