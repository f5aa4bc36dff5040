# Onset of cavitation in the LOX pump: its head falls by 5 % over 0.2 s from
# 2.0 s (e.g. a sagging tank pressure). The conventional cavitation criterion
# is a 3 % head drop (NPSH3); 5 % is just past it, well before breakdown. The
# LOX flow falls, MR_CC and MR_PI with it, and the LOX shaft speeds up.
description: "LOX pump head -5 % over 0.2 s from 2.0 s (cavitation onset), to 3.5 s"
seed: -1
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
