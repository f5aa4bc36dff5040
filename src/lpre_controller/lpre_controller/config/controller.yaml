# Tuning of the four controllers: the single source of their numbers.
# Read by the controller node (--params-file, scripts/sil.py passes it) and by
# lpre_controller.registry.build_controller for in-process runs, campaigns and
# tests. Keys are the fields of lpre_controller.settings (units in the names;
# non-dimensional otherwise). The MPC and LQR weights q_diag, r_diag and
# k_i_diag_1_s and the PID's loop_gain and ti_s are written here by
# scripts/tune.py --controller {mpc,lqr,pid} (Gaussian-process optimisation of
# closed-loop KPIs, docs/controllers.md); the rest are the settings' defaults.
lpre_controller:
  ros__parameters:
    controller: mpc
    mpc:
      dt_s: 0.01
      n_p: 10
      n_u: 5
      q_diag: [2766.95, 2766.95, 66531.9, 3326.6, 332.66, 332.66, 7709.05, 385452.0, 385452.0, 385452.0, 385452.0, 7709.05]
      r_diag: [0.0443609, 0.0443609, 0.0443609, 0.0443609, 0.0443609]
      integral_states: x_z
      kappa_fraction: 0.5
      n_scenarios: 3
      disturbance_modulus: 0.1
      disturbance_profile: initial
      mirror_scenarios: true
      terminal_scope: nominal
      slack_granularity: family
      state_slack_penalty: 1000.0
      terminal_slack_penalty: 1000.0
      solver: daqp
      ipopt_tol: 1.0e-12
      ipopt_max_iter: 1000
      ellipsoid_tol: 1.0e-08
      max_cuts: 30
      daqp_primal_tol: 1.0e-09
      k_i_diag_1_s: [143.589, 143.589, 143.589, 143.589, 143.589]
      # Offset-free correction (offset_free.py; docs/controllers.md, "Offset-free
      # correction", has the runs behind these values): beta 0.05, a filter
      # time constant of ~0.2 s (0.1 leaves 0.09-0.11 % at 0.7; 0.02 has not
      # converged by 3 s, 0.12 % in MR_CC at nominal, 0.25 % in MR_GG at 0.7);
      # |du_s| <= 1, one nominal section (0.2 cut the
      # target at 1.2, which asks for up to 0.9); no correction until every
      # tracked error has stayed within 10 % for 0.1 s (the end of the start
      # transient; 4 % is never reached on some dispersed engines at 0.7, and
      # learning from the first step raised the nominal overshoot).
      # These were chosen with the earlier plant and start (commit 898c6b1)
      # and kept: scripts/tune.py tunes the weights above with them on.
      offset_free: true
      offset_free_gain: 0.05
      offset_free_max_shift: 1.0
      offset_free_gate: 0.1
      offset_free_gate_s: 0.1
      # Far from the reference the MPC predicts with f_s linearised at the engine's
      # operating point (robust_mpc.py; docs/controllers.md, "Far from the
      # reference"): the 0.7 -> 1.2 throttle step of scenario mixture_band
      # otherwise drove MR_CC to 27.7 (the gain of mdot_VCH on A_VCH is 0.77 at
      # 0.7, 0.11 at 1.2). 20 %: twice the largest tracked error at the
      # hand-over of the three operating points (10.4 % at 0.7, 4.8 % nominal,
      # 3.0 % at 1.2), so their runs keep the reference's model throughout.
      # Rebuilt after 0.1 (a tenth of the nominal section or of the tracked
      # quantities; every step instead gave the same mixture-ratio extremes).
      operating_point_gate: 0.2
      operating_point_step: 0.1
    pid:
      dt_s: 0.01
      loop_gain: [1.0, 1.0, 1.0, 1.0]
      ti_s: [0.08, 0.08, 0.08, 0.08]
      td_s: [0.0, 0.0, 0.0, 0.0]
      derivative_filter_s: 0.02
      antiwindup_s: 0.05
      # Static decoupler of the paired steady-state gain (pid.py; the search on
      # the plain decentralised loops and the decoupled one are in
      # docs/controllers.md, "Tuning the baselines").
      decoupler: true
    lqr:
      dt_s: 0.01
      q_diag: [43.8531, 43.8531, 20000.0, 1000.0, 100.0, 100.0, 100.0, 5000.0, 5000.0, 5000.0, 5000.0, 100.0]
      r_diag: [1000.0, 1000.0, 1000.0, 1000.0, 1000.0]
      s_diag: [100.0, 100.0, 100.0, 100.0]
      k_i_diag_1_s: [0.05, 0.05, 0.05, 0.05]
      # The MPC's offset-free correction with the MPC's settings (lqr.py;
      # docs/controllers.md, "Tuning the baselines").
      offset_free: true
      offset_free_gain: 0.05
      offset_free_max_shift: 1.0
      offset_free_gate: 0.1
      offset_free_gate_s: 0.1
    ol: {dt_s: 0.01, rate_limited: true}
