"""The Foxglove layout (docs/foxglove/lpre_layout.json, lpre_plant.recording.foxglove_layout):
valid JSON, the generator's output, and every message path in it names an element that
a recording holds, labelled with that element's name; the user script's fields are the
ones the panels read."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from lpre_plant.graph import contract as itf
from lpre_plant.model.limits import nominal_limits
from lpre_plant.recording.foxglove_layout import (
    BANDS_FIELDS,
    BANDS_TOPIC,
    element_path,
    layout_json,
)
from lpre_plant.recording.layout import msgtype_for
from lpre_plant.recording.qos import OfferedQos
from lpre_plant.recording.reader import read_info, read_vectors
from lpre_plant.recording.writer import BagWriter
from recording_files import ns

LAYOUT = Path(__file__).resolve().parents[3] / "docs" / "foxglove" / "lpre_layout.json"
_PATH = re.compile(r"^(?P<topic>/[\w/]+)\.data\[(?P<index>\d+)\]$")


def _panels(node):
    if isinstance(node, dict):
        if node.get("type") == "panel":
            yield node
        for value in node.values():
            yield from _panels(value)
    elif isinstance(node, list):
        for value in node:
            yield from _panels(value)


def _series(doc):
    for panel in _panels(doc["content"]):
        for series in panel["config"].get("paths", []):
            yield panel["panelType"], series


@pytest.fixture(scope="module")
def doc():
    return json.loads(LAYOUT.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A recording of every vector topic of the contract, two messages each."""
    path = tmp_path_factory.mktemp("layout") / "run.mcap"
    with BagWriter(path) as writer:
        for topic, entry in itf.VECTOR_TOPICS.items():
            writer.add_topic(topic, msgtype_for(topic), [OfferedQos.from_spec(entry.qos)])
            for t in (1.5, 1.51):
                values = 1.0 + np.arange(len(entry.names), dtype=float)
                writer.write(topic, ns(t), serialize_message(itf.pack(t, values, entry.names)))
    return read_vectors(path), read_info(path)


def test_the_layout_file_is_valid_json_and_what_the_generator_writes(doc):
    assert LAYOUT.read_text(encoding="utf-8") == layout_json(), (
        "docs/foxglove/lpre_layout.json is stale: python -m "
        "lpre_plant.recording.foxglove_layout docs/foxglove/lpre_layout.json")
    assert doc["version"] == 1 and doc["content"]["type"] == "split"


def test_every_recorded_path_names_an_element_the_recording_holds_by_its_name(doc, recording):
    series, info = recording
    recorded_paths = 0
    for panel_type, entry in _series(doc):
        value = entry["value"]
        if value.startswith(BANDS_TOPIC + "."):
            continue
        match = _PATH.match(value)
        assert match, f"{panel_type}: {value!r} is not TOPIC.data[i]"
        topic, index = match["topic"], int(match["index"])
        assert topic in info.channels, f"{value}: {topic} not recorded"
        names = series[topic].names
        assert 1 <= index <= len(names), f"{value}: {topic} has data[0..{len(names)}]"
        assert entry["label"] == names[index - 1], f"{value} is {names[index - 1]}"
        recorded_paths += 1
    assert recorded_paths >= 20


def test_the_panels_show_what_the_issue_asks_for(doc):
    labels = {entry["label"] for _, entry in _series(doc)}
    wanted = {"p_CC", "p_CC_r", "p_CC_band_lo", "p_CC_band_hi", "MR_CC", "MR_GG", "MR_PI",
              "omega_H", "omega_O", "omega_max_H", "omega_max_O", "solve_time_ms", "status",
              "phase", *itf.SEQUENCE_EVENT_NAMES, *itf.SECTION_NAMES, *itf.ANGLE_NAMES}
    assert wanted <= labels, wanted - labels
    assert element_path(itf.TOPIC_STATE, "p_CC") == "/lpre/state.data[3]"
    assert element_path(itf.TOPIC_CONTROLLER_STATUS, "phase") == "/lpre/controller_status.data[9]"
    with pytest.raises(KeyError, match=r"/lpre/state has no element 'p_cc'"):
        element_path(itf.TOPIC_STATE, "p_cc")


def test_the_script_outputs_every_field_the_panels_read_from_recorded_inputs(doc, recording):
    series, _ = recording
    (script,) = doc["userScripts"].values()
    source = script["sourceCode"]
    inputs = json.loads(re.search(r"export const inputs = (\[.*?\]);", source)[1])
    assert all(topic in series for topic in inputs)
    assert re.search(r'export const output = "([^"]+)";', source)[1] == BANDS_TOPIC
    declared = re.findall(r"^\s+(\w+): number;$", source, re.M)
    block = source[source.rindex("return {"):]
    returned = re.findall(r"^\s+(\w+): [^;\n]+,$", block, re.M)
    assert declared == list(BANDS_FIELDS) and sorted(returned) == sorted(BANDS_FIELDS)
    read = {entry["value"].split(".", 1)[1] for _, entry in _series(doc)
            if entry["value"].startswith(BANDS_TOPIC + ".")}
    assert read <= set(BANDS_FIELDS) and read
    # p_CC_r is p_CC of the reference, data[1 + index of p_CC]
    index = int(re.search(r"pccRef = event\.message\.data\[(\d+)\]", source)[1])
    assert series[itf.TOPIC_REFERENCE].names[index - 1] == "p_CC"
    lim = nominal_limits()
    assert f"MR_GG_max: {lim.mr_gg[1]!r}," in source
    assert f"omega_max_O: {lim.omega_max[1]!r}," in source
