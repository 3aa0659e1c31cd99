"""planner package of stanceplan: stance evaluation, foothold maps, quasistatic plans.

Names are imported lazily (on first access), so that ``stanceplan`` subcommands that do not need
Pinocchio or OMPL start quickly.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "FootholdMap",
    "PlannerError",
    "Stance",
    "StanceEvaluation",
    "StanceEvaluator",
    "build_foothold_map",
]

_LAZY = {
    "FootholdMap": "planner.foothold_map",
    "PlannerError": "planner.errors",
    "Stance": "planner.stance",
    "StanceEvaluation": "planner.stance",
    "StanceEvaluator": "planner.stance",
    "build_foothold_map": "planner.foothold_map",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'planner' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
