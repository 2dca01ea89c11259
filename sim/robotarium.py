"""The Robotarium's constants (docs/method.md sec. 2): the one home of every number the testbed fixes.

Everything that needs the arena, the control period, a robot's size or speed
limits, or the collision certificate's defaults imports them from here (the
scenario defaults, the robot kinds, the world, the safety filter, plots and
the Rerun view, the benchmark instances).
"""

from __future__ import annotations

# Arena: x in [-1.6, 1.6] m, y in [-1.0, 1.0] m.
ARENA_X_MIN, ARENA_X_MAX = -1.6, 1.6
ARENA_Y_MIN, ARENA_Y_MAX = -1.0, 1.0

DT = 0.033  # s, the control period
ROBOT_DIAMETER = 0.11  # m (GRITSbot)
ROBOT_RADIUS = ROBOT_DIAMETER / 2

# Ground robot (unicycle) limits and the look-ahead distance of its output point
# (some Robotarium code uses 0.03; the paper's reference code 0.05).
V_MAX = 0.2  # m/s
OMEGA_MAX = 3.6  # rad/s
LOOK_AHEAD = 0.05  # m, l_p

# The reference code's u_max: the per-axis limit on every robot's output-point velocity.
OUTPUT_SPEED_MAX = 0.2  # m/s

# Collision barrier certificate (rps/utilities/barrier_certificates.py uses 0.12-0.17 m and 100-150).
SAFETY_RADIUS = 0.17  # m
BARRIER_GAIN = 100.0
