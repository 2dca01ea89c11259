"""The task-allocation MIQP: exact solver, row builders, specialization law, allocator process."""
from allocator.instance import InstanceError, parse_instance, solve_instance
from allocator.miqp import solve
from allocator.problem import Params, Problem, Solution

__all__ = ["InstanceError", "Params", "Problem", "Solution", "parse_instance", "solve", "solve_instance"]
