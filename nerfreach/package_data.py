"""The data files shipped inside the package, listed without importing the subpackages.

``packaged_names("scenarios")`` lists ``nerfreach/scenarios/*.yaml`` by stem. The loaders
(``nerfreach.scenarios.PACKAGED_SCENARIOS``, ``nerfreach.campaigns.schema.PACKAGED_CAMPAIGNS``)
and the command line's help read the same list, so a new file is known everywhere at once;
reading it here imports nothing heavy, so ``nerfreach --help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["packaged_names"]

_PACKAGE = Path(__file__).resolve().parent


def packaged_names(subpackage: str, suffix: str = ".yaml") -> tuple[str, ...]:
    """The sorted stems of the ``suffix`` files in the folder of ``nerfreach.<subpackage>``."""
    return tuple(sorted(path.stem for path in (_PACKAGE / subpackage).glob(f"*{suffix}")))
