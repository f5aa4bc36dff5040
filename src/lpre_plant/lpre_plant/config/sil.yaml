# Parameters of the SIL graph's plant-side nodes (ROS 2 parameter file).
# scripts/sil.py passes it to every node with --params-file; its own
# command-line choices (seed, mode, ...) override it with -p.
/**:
  ros__parameters:
    seed: -1                  # dispersion seed; negative: nominal engine and sequence
    t_start_s: 0.0            # start of the run: the start command (1.5: the continuous window alone)
    handover_s: 1.5           # start sequence -> closed loop (seed paper Sec. 2: from 1.5 s)
    t_end_s: 3.0              # end of the run (seed paper Sec. 4)
    tick_s: 0.001             # plant and actuator tick
    control_period_s: 0.01    # controller period (seed paper Sec. 3.2)
    mode: lockstep            # lockstep | realtime
lpre_plant:
  ros__parameters:
    input_timeout_s: 30.0     # lockstep: longest wait for a tick's valve angles
    ready_timeout_s: 30.0     # longest wait for the graph at start
    realtime_factor: 1.0      # realtime: simulated seconds per wall second
lpre_actuator:
  ros__parameters:
    clock_timeout_s: 1.0      # stop this long after the plant left the graph
lpre_conversion:
  ros__parameters:
    clock_timeout_s: 1.0
