"""The layout of a recording: the names and limits of rosbag2's MCAP storage that the
writer, the readers and recovery share, and the message type of each topic of the graph.

A recording is one ``.mcap`` file with profile ``ros2``, one ``ros2msg`` schema
per message type (see `lpre_plant.recording.schemas`), one ``cdr`` channel per
topic whose metadata holds ``offered_qos_profiles`` (see
`lpre_plant.recording.qos`) and ``topic_type_hash``, messages logged at the
simulation time in ns, and a ``rosbag2`` metadata record whose
``serialized_metadata`` is the bag's metadata YAML (rosbag2 version 9).

This module imports no rclpy.
"""

from __future__ import annotations

from typing import Any

import yaml

from lpre_plant.errors import RecordingError
from lpre_plant.graph import contract as itf

__all__ = [
    "CLOCK_TYPE",
    "DEFAULT_CHUNK_SIZE",
    "INFINITE_NS",
    "MAX_LOG_TIME_NS",
    "MAX_PLAUSIBLE_TIME_NS",
    "MAX_PLAUSIBLE_TIME_S",
    "MESSAGE_ENCODING",
    "METADATA_KEY",
    "METADATA_NAME",
    "NS_PER_S",
    "PROFILE",
    "ROSBAG2_VERSION",
    "SCHEMA_ENCODING",
    "VECTOR_TYPE",
    "dump_yaml",
    "msgtype_for",
]

VECTOR_TYPE = "std_msgs/msg/Float64MultiArray"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
PROFILE = "ros2"
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"
METADATA_NAME = "rosbag2"
METADATA_KEY = "serialized_metadata"
#: rosbag2's metadata version whose YAML the writer writes (Jazzy's).
ROSBAG2_VERSION = 9
#: Chunk size [bytes]: small, so a killed recorder loses little.
DEFAULT_CHUNK_SIZE = 64 * 1024
#: rmw's "infinite" duration, as a publisher's QoS reports it [ns].
INFINITE_NS = 2**63 - 1
#: Nanoseconds per second.
NS_PER_S = 1_000_000_000
#: The largest log time an MCAP message can carry (a uint64) [ns].
MAX_LOG_TIME_NS = 2**64 - 1
#: The plausible span of a stamp: 0 <= t <= this [s] (11.6 days of simulation time, far
#: beyond any run, far inside int64 ns). The recorder logs a message stamped outside it at
#: its receive time; the readers and the player skip such a message.
MAX_PLAUSIBLE_TIME_S = 1.0e6
#: `MAX_PLAUSIBLE_TIME_S` in ns.
MAX_PLAUSIBLE_TIME_NS = 10**15


def msgtype_for(topic: str) -> str:
    """The message type of a topic of the graph (``/clock`` or a vector topic)."""
    if topic == itf.TOPIC_CLOCK:
        return CLOCK_TYPE
    if topic in itf.VECTOR_TOPICS:
        return VECTOR_TYPE
    known = ", ".join([itf.TOPIC_CLOCK, *itf.VECTOR_TOPICS])
    raise RecordingError(f"unknown topic {topic!r}: not in the topic contract ({known})")


def dump_yaml(data: Any) -> str:
    """``data`` as the block-style YAML rosbag2 writes (keys in their given order)."""
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False)
