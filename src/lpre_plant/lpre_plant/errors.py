"""Exceptions of the lpre_plant package (model, graph, recording, evaluation).

`LprePlantError` is the root: ``except LprePlantError`` catches whatever this
package raises on purpose. Each class also subclasses the builtin a caller
would catch anyway (ValueError for unusable input, RuntimeError for a step
that failed), so code that does not know this module still handles the
error sensibly.
"""

__all__ = [
    "OutputFolderError",
    "EquilibriumError",
    "IntegrationError",
    "KpiError",
    "LprePlantError",
    "MessageError",
    "ModelError",
    "ParameterError",
    "RecordingError",
]


class LprePlantError(Exception):
    """Root of the exceptions of lpre_plant."""


class MessageError(LprePlantError, ValueError):
    """A topic message (or the values to pack into one) breaks the layout contract.

    Raised for a wrong element count, wrong or missing labels, a non-finite
    value or a message of the wrong type. The receiving node logs it, drops the
    message and keeps its last good input.
    """


class ModelError(LprePlantError, ValueError):
    """Engine parameters or a model input are outside what the model accepts."""


class ParameterError(LprePlantError, ValueError):
    """A node's ROS parameter is missing or has a value the node does not accept.

    Raised while a node reads its parameters, with a message that names the
    parameter, what was expected and what came; the node then does not start
    (`lpre_plant.graph.node_support.run_node`: one line on stderr, exit 2).
    """


class IntegrationError(LprePlantError, RuntimeError):
    """The plant's integrator stopped or its state became non-finite."""


class EquilibriumError(LprePlantError, RuntimeError):
    """Newton's method found no equilibrium of a model for the valve sections given."""


class KpiError(LprePlantError, ValueError):
    """A trajectory, setpoint or window handed to the KPI computation is unusable.

    Raised for mismatching shapes, a time vector that does not strictly
    increase, non-finite samples, or a window that holds no sample.
    """


class RecordingError(LprePlantError, RuntimeError):
    """A recording cannot be written, read, recovered or replayed as asked.

    Raised for an output that exists already, a missing message definition, a
    file that is not a rosbag2-style MCAP, a truncated file read without
    ``allow_truncated``, or a topic that the recording does not hold.
    """


class OutputFolderError(LprePlantError, ValueError):
    """An output folder that cannot be used (a file, unwritable, or holding another run);
    the message is one line."""
