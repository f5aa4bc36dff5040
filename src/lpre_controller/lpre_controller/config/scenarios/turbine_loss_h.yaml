# The LH2 turbine loses 10 % of its efficiency at 2.0 s (a step: nozzle or blade
# damage [est]); 10 % is beyond the fleet scatter the dispersion draws (2 %
# one sigma, clipped at 3 sigma: 6 %), so it is a fault, not a dispersed engine.
# The controller has to open the GG to keep p_CC and the mixture ratios.
description: "LH2 turbine efficiency -10 % (step) at 2.0 s, nominal point, to 3.5 s"
seed: -1
point: nominal
start: reference
handover_s: 1.5
t_end_s: 3.5
faults:
  - kind: turbine_efficiency_loss
    turbine: H
    t_s: 2.0
    magnitude: 0.10
    ramp_s: 0.0
