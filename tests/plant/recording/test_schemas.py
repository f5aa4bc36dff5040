"""lpre_plant.recording.schemas: the ros2msg schema texts and the type hashes."""

from __future__ import annotations

import pytest
from rosbags.typesys.msg import get_types_from_msg

from lpre_plant.errors import RecordingError
from lpre_plant.recording import schemas
from lpre_plant.recording.layout import CLOCK_TYPE, VECTOR_TYPE
from lpre_plant.recording.schemas import message_definition, type_hash

SEPARATOR = "\n" + "=" * 80 + "\n"


def test_schema_text_is_the_installed_msg_files_with_rosbag2_separators():
    text = message_definition(VECTOR_TYPE)
    own = schemas._interface_file("std_msgs", "msg", "Float64MultiArray", ".msg").read_text()
    layout = schemas._interface_file("std_msgs", "msg", "MultiArrayLayout", ".msg").read_text()
    dim = schemas._interface_file("std_msgs", "msg", "MultiArrayDimension", ".msg").read_text()

    assert text == (
        own
        + SEPARATOR
        + "MSG: std_msgs/MultiArrayLayout\n"
        + layout
        + SEPARATOR
        + "MSG: std_msgs/MultiArrayDimension\n"
        + dim
    )
    clock = message_definition(CLOCK_TYPE)
    assert SEPARATOR + "MSG: builtin_interfaces/Time\n" in clock
    assert "int32 sec" in clock and "uint32 nanosec" in clock


@pytest.mark.parametrize("msgtype", [VECTOR_TYPE, CLOCK_TYPE])
def test_rosbags_parses_the_schema_text(msgtype):
    types = get_types_from_msg(message_definition(msgtype), msgtype)

    assert msgtype in types
    if msgtype == VECTOR_TYPE:
        assert {"std_msgs/msg/MultiArrayLayout", "std_msgs/msg/MultiArrayDimension"} <= set(types)


def test_type_hash_is_rihs01():
    assert type_hash(VECTOR_TYPE) != type_hash(CLOCK_TYPE)
    for msgtype in (VECTOR_TYPE, CLOCK_TYPE):
        prefix, digest = type_hash(msgtype).split("_")
        assert prefix == "RIHS01" and len(digest) == 64 and int(digest, 16) >= 0


def test_unknown_message_type_is_a_clear_error():
    with pytest.raises(RecordingError, match=r"no \.msg file for std_msgs/msg/NoSuchType"):
        message_definition("std_msgs/msg/NoSuchType")
    with pytest.raises(RecordingError, match="is not 'package/Type'"):
        message_definition("Float64MultiArray")

