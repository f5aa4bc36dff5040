"""Scoring a run (no rclpy): the KPIs of the seed paper, the one scoring path for
recordings and in-process runs, the report and its plots.

* `kpis` - `compute_kpis` on arrays at one time base, the `Kpis` of a run;
* `scoring` - the one scoring path: commands held onto the state times, their
  rates, `score_run` against `scoring_limits()`, `score_plateaus` per plateau;
* `plateaus` - a moving reference cut into segments of constant reference, the
  KPIs of each plateau (a segment at least `MIN_PLATEAU_S` long);
* `recorded_run` - the arrays the KPIs need (the true state when recorded), the
  references in force and the events, read from a recording;
* `events` - ignitions and the hand-over found in a recording, scenario faults;
* `report` - kpis.json, the plots and the KPI table of scripts/report.py;
* `plots` - the report's four plots; `figures` - a Figure and its PNG file.
"""
