# The paper's throttle-up to 1.2 with the LH2 turbine losing 10 % of its
# efficiency over 0.2 s from 2.0 s, while p_CC is being raised: the GG must
# give more power just when the envelope's edge asks for the most.
description: "Throttle-up to 1.2 from 2.0 s with the LH2 turbine losing 10 % meanwhile"
seed: -1
throttle:
  points: [[1.5, 1.0], [2.0, 1.0], [2.0, 1.2], [3.5, 1.2]]
  rate_max_per_s: 0.5
start: reference
handover_s: 1.5
t_end_s: 3.5
faults:
  - kind: turbine_efficiency_loss
    turbine: H
    t_s: 2.0
    magnitude: 0.10
    ramp_s: 0.2
