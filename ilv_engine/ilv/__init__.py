"""The 5D indirect light vector cache: records, hashed grid x icosahedron, validity criteria (paper
sections 2.1, 3, 4.2-4.4). ``cache`` says which module holds which part."""
from .cache import ILVCache, ILVSettings
from .cover import RecordPolicy
from .criteria import Criteria
from .lookup import Lookup

__all__ = ["Criteria", "ILVCache", "ILVSettings", "Lookup", "RecordPolicy"]
