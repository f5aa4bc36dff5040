# The maximum point (p_CC_r 1.2) on dispersed engine 11, another of the three
# engines of the maximum-point campaign (docs/results.md, "Robustness campaign";
# draw_dispersion(11), no fault) on which the tuned PID keeps omega_O above its
# 1.13 bound past 1.9 s. Measured in process: every limit held from 1.659 s
# (MPC), 1.772 s (LQR), 2.006 s (PID).
description: "Maximum point on dispersed engine 11: omega_O binds past 1.9 s for the PID"
seed: 11
point: maximum
start: reference
handover_s: 1.5
t_end_s: 3.0
