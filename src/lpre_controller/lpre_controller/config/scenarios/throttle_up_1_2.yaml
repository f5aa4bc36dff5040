# The seed paper's throttle-up: from the nominal point to
# p_CC_r = 1.2 after the start-up, at the bench's setpoint rate limit of
# 0.5 /s (schedule.SetpointLimiter's default): 1.0 until 2.0 s, 1.2 from
# 2.4 s, held to 3.5 s.
description: "Seed paper's throttle-up: p_CC_r 1.0 to 1.2 from 2.0 s at 0.5 /s, to 3.5 s"
seed: -1
throttle:
  points: [[1.5, 1.0], [2.0, 1.0], [2.0, 1.2], [3.5, 1.2]]
  rate_max_per_s: 0.5
start: reference
handover_s: 1.5
t_end_s: 3.5
