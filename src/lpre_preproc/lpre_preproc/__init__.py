"""Equilibrium reference generator (setpoint -> reference) of the LPRE SIL bench."""

__version__ = "0.1.0"
