"""The 5D indirect light vector cache: records, kd-tree x icosahedron, validity criteria (paper sections 2.1, 3, 4.2-4.4)."""
from .cache import ILVCache, ILVSettings
from .criteria import Criteria

__all__ = ["Criteria", "ILVCache", "ILVSettings"]
