"""The robot models, by their short import path: each kind's home is its module in sim/kinds/.

Every robot kind has a 2-D input and a 2-D output point on which the task CBFs
are written. The allocator commands every robot the same way, as a velocity w
of its output point (|w_k| <= output_speed_limit per axis, the reference code's
u_max); each body maps w to its native input, as the Robotarium's si_to_uni
mapping does, and the safety filter enforces the body's own limits. That keeps
the MIQP's cost ||w||^2 and its limits in metres per second for every kind.
"""

from mrta.sim.kinds import ROBOT_KINDS, RobotModel, SingleIntegrator, Unicycle, nominal_step

__all__ = ["ROBOT_KINDS", "RobotModel", "SingleIntegrator", "Unicycle", "nominal_step"]
