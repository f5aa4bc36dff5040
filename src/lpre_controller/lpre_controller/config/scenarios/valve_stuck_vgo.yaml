# The GG oxidiser valve seizes at 2.0 s, during the closed loop: VGO sets the
# GG's mixture ratio, hence the turbine inlet temperature and the power of both
# turbopumps; the controller keeps the four other valves. At the nominal point
# the valve sticks near its set angle, so the case tests that the loop stays
# stable and holds p_CC without it; combined with a setpoint change it would
# also test authority (see turbine_loss_during_throttle).
description: "GG LOX valve VGO stuck from 2.0 s at the nominal point, to 3.5 s"
seed: -1
point: nominal
start: reference
handover_s: 1.5
t_end_s: 3.5
faults:
  - kind: valve_stuck
    valve: VGO
    t_s: 2.0
