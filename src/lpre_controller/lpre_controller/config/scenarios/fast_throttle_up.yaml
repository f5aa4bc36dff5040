# The fastest throttle-up to 1.2: the start sequence ramps straight to the
# maximum point's u_r and the closed loop takes over at 1.0 s, before the
# start's speed overshoot (1.13 / 1.155 at 1.30 s towards 1.2, docs/model.md).
# A throttle-up after 1.5 s does not bind the speed bound in this model (a
# 1.0 -> 1.2 step at 5 /s peaks at 1.09); this one does. Measured in process:
# over the whole run every controller overspeeds omega_O before 1.5 s (peaks PID
# 1.21, LQR 1.18, MPC 1.178); in the seed paper's window from 1.5 s the PID and LQR
# are still above the 1.13 bound (by 0.021 and 0.034, to 1.568 and 1.641 s), the MPC,
# which has the bound, is back under it by 1.487 s and holds it throughout.
description: "Straight to p_CC_r 1.2, loop from 1.0 s: the turbopump speed bound binds"
seed: -1
point: maximum
start: reference
handover_s: 1.0
t_start_s: 1.0
t_end_s: 3.0
