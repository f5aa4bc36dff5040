"""Exceptions of the lpre_preproc package.

`LprePreprocError` is the root. Both setpoint errors are ValueErrors: a
refused setpoint is bad input, whatever the reason. The node catches
`SetpointError` (the base) and reports its message as the reason of the
refused parameter change; the last good reference stays.
"""

__all__ = ["InfeasibleSetpoint", "LprePreprocError", "SetpointError"]


class LprePreprocError(Exception):
    """Root of the exceptions of lpre_preproc."""


class SetpointError(LprePreprocError, ValueError):
    """A setpoint that is malformed (size, non-finite) or outside the accepted envelope."""


class InfeasibleSetpoint(SetpointError):
    """A well-formed setpoint for which f_c has no admissible equilibrium.

    Raised when the flows it asks for are not positive, when no equilibrium is
    found, when one needs a valve beyond its full opening, or when the
    equilibrium breaks an operational limit.
    """
