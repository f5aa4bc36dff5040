# Part of the chamber's LOX injector elements clog at 2.0 s: the fixed loss of
# the VCO line (line and injector) rises 1.5 times, i.e. 18 % of its flow area
# lost (loss ~ 1/A^2: 1 - 1/sqrt(1.5)). At nominal the fixed part drops ~13 bar,
# so ~7 bar more, which the controller must take back from the VCO valve.
description: "Chamber LOX injector blockage (VCO fixed loss x1.5) at 2.0 s, to 3.5 s"
seed: -1
point: nominal
start: reference
handover_s: 1.5
t_end_s: 3.5
faults:
  - kind: line_blockage
    line: VCO
    t_s: 2.0
    loss_factor: 1.5
