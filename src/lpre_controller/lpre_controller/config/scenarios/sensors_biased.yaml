# The nominal point with the chamber pressure read 1 % high and the LH2 pump
# speed 0.5 % low (constant biases: a transducer's zero shift, within the
# 0.25 % FS x 1.5 full scale class's repeatable part taken as a few sigma), no
# noise: what a bias costs in static error.
description: "Nominal point, p_CC read +1 % and omega_H -0.5 % (constant biases)"
seed: -1
point: nominal
start: reference
handover_s: 1.5
t_end_s: 3.0
sensors:
  bias:
    p_CC: 0.01
    omega_H: -0.005
