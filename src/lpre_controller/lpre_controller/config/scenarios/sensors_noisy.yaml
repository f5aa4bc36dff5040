# The nominal point measured by sensors of the engine-test-bench class
# (sensors.py, `bench_class`: pressures 0.375 %, speeds 0.1 %, derived flows
# 0.8-2 % of nominal, one sigma, white), sensor seed 1.
description: "Nominal point with bench-class white sensor noise (sensors.py bench_class)"
seed: -1
point: nominal
start: reference
handover_s: 1.5
t_end_s: 3.0
sensors:
  preset: bench_class
  seed: 1
