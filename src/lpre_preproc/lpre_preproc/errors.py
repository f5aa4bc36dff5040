"""Exceptions of the preprocessor library.

Both are ValueErrors: a refused setpoint is bad input, whatever the reason.
The node catches `SetpointError` (the base) and reports its message as the
reason of the refused parameter change; the last good reference stays.
"""

__all__ = ["InfeasibleSetpoint", "SetpointError"]


class SetpointError(ValueError):
    """A setpoint that is malformed (size, non-finite) or outside the accepted envelope."""


class InfeasibleSetpoint(SetpointError):
    """A well-formed setpoint for which f_c has no admissible equilibrium.

    Raised when the flows it asks for are not positive, when no equilibrium is
    found, when one needs a valve beyond its full opening, or when the
    equilibrium breaks an operational limit.
    """
