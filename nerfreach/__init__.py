"""nerfreach: safe navigation among NeRF-learned objects via polytopic reachable sets."""

from nerfreach.errors import NerfreachError

__all__ = ["NerfreachError"]
__version__ = "0.1.0"
