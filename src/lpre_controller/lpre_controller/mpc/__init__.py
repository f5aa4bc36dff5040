"""The robust quasi-infinite-horizon MPC: problem, terminal set, constraints, offset-free
correction and its two solver paths (DAQP, IPOPT)."""
