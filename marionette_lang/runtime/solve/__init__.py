"""Joint positions back to joint angles (docs/solver.md): the walk down the tree (`solver`), its
plan per body (`plan`), the angle steps (`angles`, `orient`), branch choice (`branch`) and the
row arithmetic every step shares (`rows`)."""

from marionette_lang.runtime.solve.solver import LengthWarning, Plan, Solution, plan_for, solve, steps_for

__all__ = ["LengthWarning", "Plan", "Solution", "plan_for", "solve", "steps_for"]
