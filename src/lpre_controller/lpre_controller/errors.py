"""Exceptions of the lpre_controller package.

`LpreControllerError` is the root: ``except LpreControllerError`` catches
whatever this package raises on purpose. Each class also subclasses the
builtin a caller would catch anyway, so code that does not know this module
still handles the error sensibly.
"""

__all__ = ["ControllerError", "LpreControllerError", "ScenarioError", "SolverError"]


class LpreControllerError(Exception):
    """Root of the exceptions of lpre_controller."""


class ControllerError(LpreControllerError, ValueError):
    """A controller setting, reference, state or previous command is unusable.

    Raised with a message that says what was expected and what came, e.g. a
    weight vector of the wrong length, a non-positive period or a reference
    with non-finite elements.
    """


class SolverError(LpreControllerError, RuntimeError):
    """A numerical solver (QP, NLP, Riccati or Lyapunov equation) did not succeed."""


class ScenarioError(LpreControllerError, ValueError):
    """A scenario file (lpre_controller.bench.scenario) that cannot be run.

    Raised before any run starts, with one line `scenario FILE: key: reason`
    naming the file, the key and what is wrong (an unknown key, a wrong type,
    a time outside the run, an impossible magnitude, a name not in the library).
    """
