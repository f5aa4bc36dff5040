# The LOX-turbine hot-gas valve's servo loses three quarters of its bandwidth
# and rate from 1.6 s (a failing hydraulic supply or a worn pilot stage [est]):
# wn 40 -> 10 rad/s, below the 20-60 rad/s of engine-data.md, and a full
# stroke in 2 s instead of 0.5 s. The controller's model still assumes the
# healthy servo. A setpoint step to p_CC_r 1.1 at 2.0 s makes the valve move.
description: "VGC servo at 1/4 bandwidth and rate from 1.6 s; throttle 1.0 to 1.1 at 2.0 s"
seed: -1
throttle:
  points: [[1.5, 1.0], [2.0, 1.0], [2.0, 1.1], [3.5, 1.1]]
  rate_max_per_s: 0.5
start: reference
handover_s: 1.5
t_end_s: 3.5
faults:
  - kind: servo_degraded
    valve: VGC
    t_s: 1.6
    bandwidth_factor: 0.25
    rate_factor: 0.25
