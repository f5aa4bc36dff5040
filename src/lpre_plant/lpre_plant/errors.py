"""Exceptions of the LPRE bench libraries.

Each class subclasses the builtin a caller would catch anyway, so code that
does not know this module still handles the error sensibly.
"""

__all__ = ["MessageError", "ModelError", "RecordingError", "SolverError"]


class MessageError(ValueError):
    """A topic message (or the values to pack into one) breaks the layout contract.

    Raised for a wrong element count, wrong or missing labels, a non-finite
    value or a message of the wrong type. The receiving node logs it, drops the
    message and keeps its last good input.
    """


class ModelError(ValueError):
    """Engine parameters or a model input are outside what the model accepts."""


class SolverError(RuntimeError):
    """A numerical solver (integrator, root finder, QP/NLP solver) did not succeed."""


class KpiError(ValueError):
    """A trajectory, setpoint or window handed to the KPI computation is unusable.

    Raised for mismatching shapes, a time vector that does not strictly
    increase, non-finite samples, or a window that holds no sample.
    """


__all__ += ["KpiError"]


class RecordingError(RuntimeError):
    """A recording cannot be written, read, recovered or replayed as asked.

    Raised for an output that exists already, a missing message definition, a
    file that is not a rosbag2-style MCAP, a truncated file read without
    ``allow_truncated``, or a topic that the recording does not hold.
    """
