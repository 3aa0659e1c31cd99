"""planner package of stanceplan."""

__all__: list[str] = []
