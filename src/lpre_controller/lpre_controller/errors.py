"""Exceptions of the controller library.

Each class subclasses the builtin a caller would catch anyway, so code that
does not know this module still handles the error sensibly.
"""

__all__ = ["ControllerError", "SolverError"]


class ControllerError(ValueError):
    """A controller setting, reference, state or previous command is unusable.

    Raised with a message that says what was expected and what came, e.g. a
    weight vector of the wrong length, a non-positive period or a reference
    with non-finite elements.
    """


class SolverError(RuntimeError):
    """A numerical solver (QP, NLP, Riccati or Lyapunov equation) did not succeed."""
