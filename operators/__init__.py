"""Operators of ILV Preview (filled by later issues: clear caches, compare with Cycles)."""


def register():
    pass


def unregister():
    pass
