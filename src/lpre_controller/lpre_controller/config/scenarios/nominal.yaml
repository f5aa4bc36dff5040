# The seed paper's nominal point (Sec. 4, Table 1): p_CC_r = 1 at the nominal
# mixture ratios, nominal engine, ideal sensors, the continuous phase 1.5-3 s.
description: "Seed paper's nominal point: p_CC_r 1.0, nominal engine, 1.5-3 s"
seed: -1
point: nominal
start: reference
handover_s: 1.5
t_end_s: 3.0
