# The GG igniter lights 50 ms after its command (0.28 s), ten times the
# dispersion's one-sigma ignition scatter (5 ms): the starter alone drives the
# turbopumps longer, the chamber lights on a slower GG, and the closed loop
# takes over at 1.5 s from a start that lags the nominal one.
description: "GG ignition 50 ms late; the closed loop takes over a lagging start"
seed: -1
point: nominal
start: reference
handover_s: 1.5
t_end_s: 3.0
faults:
  - kind: gg_ignition_delay
    extra_delay_s: 0.05
