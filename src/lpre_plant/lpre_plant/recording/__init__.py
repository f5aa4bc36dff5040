"""Recordings of the bench: rosbag2-style MCAP writing, reading and recovery, and the
recorder and player nodes.

One module per concern, side by side:

* `layout` - the names and limits of rosbag2's MCAP layout, the type of each topic;
* `schemas` - the ``ros2msg`` message definitions and ``RIHS01`` type hashes;
* `qos` - publishers' QoS profiles as a channel's ``offered_qos_profiles``;
* `cdr` - CDR decoding of Float64MultiArray and Clock, a message's simulation time;
* `writer` - `BagWriter`, the MCAP writer;
* `scan` - one pass over an MCAP file, also a truncated one;
* `reader` - `iter_raw`, `read_info`, `read_vectors`, `read_clock`;
* `recovery` - `recover`, which completes the file of a killed writer;
* `command_line` - the ``--ros-args``, ``--params-file`` and ``--domain`` handling of
  scripts/record.py and scripts/replay.py;
* `recorder_node`, `player_node` - the ROS 2 nodes (the only modules that import rclpy).

The package re-exports the names a user of recordings needs; importing it
imports no rclpy.
"""

from lpre_plant.recording.qos import OfferedQos
from lpre_plant.recording.reader import iter_raw, read_clock, read_info, read_vectors
from lpre_plant.recording.recovery import recover
from lpre_plant.recording.scan import TruncatedRecordingWarning
from lpre_plant.recording.writer import BagWriter

__all__ = [
    "BagWriter",
    "OfferedQos",
    "TruncatedRecordingWarning",
    "iter_raw",
    "read_clock",
    "read_info",
    "read_vectors",
    "recover",
]
