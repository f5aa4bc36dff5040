"""The MPC's solver paths: the exact condensed QP with DAQP, the paper's NLP with IPOPT.

* `condensed_qp` - the condensed QP's layout, rows and unshifted bounds, DAQP's exit flags;
* `daqp_solver` - `FastSolver`: DAQP workspaces, this step's vectors, the fast path's solve;
* `single_ellipsoid` - the exact multiplier search for one terminal ellipsoid;
* `cutting_planes` - Kelley's cutting planes for several terminal ellipsoids;
* `ipopt_solver` - `ReferenceSolver`: the uncondensed problem with IPOPT.
"""
