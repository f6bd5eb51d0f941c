"""Caustic light vectors: the photon-based caustic cache (``cache``) and its photons (``photons``)."""
from .cache import CausticCache
from .photons import Photons, Target

__all__ = ["CausticCache", "Photons", "Target"]
