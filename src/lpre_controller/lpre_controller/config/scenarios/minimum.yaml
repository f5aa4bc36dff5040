# The seed paper's minimum point (Sec. 4, Table 1): p_CC_r = 0.7, the start
# sequence ramping the valves to its u_r (the paper's open-loop command there).
description: "Seed paper's minimum point: p_CC_r 0.7, nominal engine, 1.5-3 s"
seed: -1
point: minimum
start: reference
handover_s: 1.5
t_end_s: 3.0
