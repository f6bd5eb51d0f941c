"""The 5D indirect light vector cache: records, kd-tree x icosahedron, validity criteria (paper sections 2.1, 3, 4.2-4.4)."""
from .cache import ILVCache, ILVSettings  # noqa: F401
from .criteria import Criteria  # noqa: F401
