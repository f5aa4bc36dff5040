"""lpre_plant.recording.qos: publishers' QoS profiles in rosbag2's words and YAML."""

from __future__ import annotations

import pytest
import yaml

from lpre_plant.errors import RecordingError
from lpre_plant.graph import contract as itf
from lpre_plant.recording.qos import OfferedQos, parse_offered_qos


def test_offered_qos_round_trips_and_reads_rosbag2_integers():
    latched = OfferedQos.from_spec(itf.LATCHED_QOS)
    text = yaml.safe_dump([latched.to_dict()], sort_keys=False)

    assert parse_offered_qos(text) == (latched,)
    assert latched.durability == "transient_local" and latched.depth == 1
    old = {**latched.to_dict(), "history": 1, "reliability": 1, "durability": 1, "liveliness": 1}
    assert OfferedQos.from_dict(old) == latched
    assert parse_offered_qos("") == ()
    with pytest.raises(RecordingError, match="QoS durability must be one of"):
        OfferedQos(durability="latched")
    with pytest.raises(RecordingError, match="must be a YAML list"):
        parse_offered_qos("history: keep_last")

