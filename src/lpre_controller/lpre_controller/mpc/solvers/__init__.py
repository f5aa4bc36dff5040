"""The MPC's solver paths: the exact condensed QP with DAQP, the paper's NLP with IPOPT."""
