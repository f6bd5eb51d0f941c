"""ILV Preview: interactive global illumination for Blender (5D indirect light vectors + render cache).

Registration only; the engine lives in ``ilv_engine/``.
"""

_modules = None


def _load():
    from .ilv_engine import engine, properties, ui  # noqa: PLC0415
    from . import operators  # noqa: PLC0415

    return (properties, engine, ui, operators)


def register():
    global _modules
    _modules = _load()
    for module in _modules:
        module.register()


def unregister():
    global _modules
    for module in reversed(_modules or ()):
        module.unregister()
    _modules = None
