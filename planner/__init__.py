"""planner package of stanceplan: stance evaluation, foothold maps, quasistatic plans.

Names are imported lazily (on first access), so that ``stanceplan`` subcommands that do not need
Pinocchio or OMPL start quickly.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "FootholdMap",
    "PhaseSettings",
    "Plan",
    "PlanContact",
    "PlanState",
    "PlanVerification",
    "PlannerError",
    "SearchResult",
    "SearchSettings",
    "Stance",
    "StanceEvaluation",
    "StanceEvaluator",
    "build_foothold_map",
    "plan_scenario",
    "plan_support_phase",
    "read_plan",
    "verify_plan",
    "write_plan",
    "write_plan_html",
]

_LAZY = {
    "FootholdMap": "planner.foothold_map",
    "PhaseSettings": "planner.support_phase",
    "Plan": "planner.plan",
    "PlanContact": "planner.plan",
    "PlanState": "planner.plan",
    "PlanVerification": "planner.verify",
    "PlannerError": "planner.errors",
    "SearchResult": "planner.search",
    "SearchSettings": "planner.search",
    "Stance": "planner.stance",
    "StanceEvaluation": "planner.stance",
    "StanceEvaluator": "planner.stance",
    "build_foothold_map": "planner.foothold_map",
    "plan_scenario": "planner.search",
    "plan_support_phase": "planner.support_phase",
    "read_plan": "planner.plan",
    "verify_plan": "planner.verify",
    "write_plan": "planner.plan",
    "write_plan_html": "planner.scene",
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
