# The maximum point (p_CC_r 1.2) on dispersed engine 14: of the 100 dispersed
# engines of the maximum-point campaign (docs/results.md, "Robustness campaign";
# draw_dispersion(14), within the fleet scatter the dispersion draws, no fault),
# one of the three on which the tuned PID keeps omega_O above its 1.13 bound past
# 1.9 s (here to the end of the window). The start towards 1.2 leaves both speeds
# above their bound at 1.5 s whatever the controller. Chosen from that campaign
# for being where the baselines differ; no bound moved. Measured in process:
# every limit held from 1.685 s (MPC), 1.883 s (LQR), never (PID, omega_O 1.13+
# to 3 s).
description: "Maximum point on dispersed engine 14: the start overspeeds, omega_O binds"
seed: 14
point: maximum
start: reference
handover_s: 1.5
t_end_s: 3.0
