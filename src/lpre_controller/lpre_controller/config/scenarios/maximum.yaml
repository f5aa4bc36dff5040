# The seed paper's maximum point (Sec. 4, Table 1): p_CC_r = 1.2, where the
# turbopump speeds come closest to their bound (docs/model.md, limits).
description: "Seed paper's maximum point: p_CC_r 1.2, nominal engine, 1.5-3 s"
seed: -1
point: maximum
start: reference
handover_s: 1.5
t_end_s: 3.0
