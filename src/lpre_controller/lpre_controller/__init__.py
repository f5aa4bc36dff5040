"""Start-up controllers (MPC, PID, LQR, open loop) of the LPRE SIL bench."""

__version__ = "0.1.0"
