"""The baselines the MPC is compared with: open loop, decentralised PID, LQR."""
