# A combination: a dispersed engine (seed 7), bench-class sensor noise and the
# LOX pump's cavitation onset (head -5 % over 0.2 s from 2.0 s).
description: "Dispersed engine (seed 7), noisy sensors, LOX pump head -5 % from 2.0 s"
seed: 7
point: nominal
start: reference
handover_s: 1.5
t_end_s: 3.5
faults:
  - kind: pump_head_loss
    pump: O
    t_s: 2.0
    magnitude: 0.05
    ramp_s: 0.2
sensors:
  preset: bench_class
  seed: 7
