# A throttle-up from the nominal to the maximum point ten times faster than
# the paper's: the setpoint steps from 1.0 to 1.2 at 1.6 s with a 5 /s rate
# limit (0.04 s). Measured in process (PID, LQR, MPC): every valve's commanded
# sectional velocity reaches its limit u_max / 0.5 s (5.6, 5.6, 4.52, 4.52,
# 3.01 /s, limits.py), and no other limit is violated.
description: "Throttle-up 1.0 to 1.2 at 1.6 s with a 5 /s setpoint rate: valve rates bind"
seed: -1
throttle:
  points: [[1.5, 1.0], [1.6, 1.0], [1.6, 1.2], [3.0, 1.2]]
  rate_max_per_s: 5.0
start: reference
handover_s: 1.5
t_end_s: 3.0
