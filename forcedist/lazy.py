"""Package attributes imported on first access (PEP 562), so that importing a package, or one
of its light submodules (``robots.errors``, ``scenarios.cli``), does not load its heavy
dependencies (Pinocchio, trimesh, OMPL, meshcat): ``stanceplan --help`` starts in well under a
second. Used by the ``__init__`` of robots and scenarios (planner's keeps its own copy: it must
not import forcedist, i.e. numpy, before ``planner.cli.main`` has set up Ctrl-C); standard
library only.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_attributes"]


def lazy_attributes(
    package: str, names: Mapping[str, str], namespace: dict[str, Any]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package`` whose public ``names`` map to the modules that
    define them; ``namespace`` is the package's ``globals()`` (a name, once imported, is cached
    there so the next access is a plain lookup)."""

    def __getattr__(name: str) -> Any:  # noqa: N807 (the module hook's name)
        module = names.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:  # noqa: N807
        return sorted(set(namespace) | set(names))

    return __getattr__, __dir__
