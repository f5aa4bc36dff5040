# A throttle from the minimum to the maximum point in one step at 1.8 s with a
# 5 /s setpoint rate: the LOX side lags the hydrogen side and the mixture
# ratios dip. Measured in process: MR_PI falls below its 4.5 bound (open loop
# 4.40, PID 4.46, LQR 4.15) and MR_CC below 5.0 (open loop, LQR); the MPC, which
# re-linearises where the engine is when far from its reference (docs/controllers.md,
# "Far from the reference"), keeps MR_CC 5.55-6.30 and MR_PI 4.69-5.48.
description: "Throttle step 0.7 to 1.2 at 1.8 s with a 5 /s rate: the MR_PI/MR_CC bands bind"
seed: -1
throttle:
  points: [[1.5, 0.7], [1.8, 0.7], [1.8, 1.2], [3.0, 1.2]]
  rate_max_per_s: 5.0
start: reference
handover_s: 1.5
t_end_s: 3.0
