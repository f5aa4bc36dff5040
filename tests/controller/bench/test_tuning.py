"""The MPC tuner's pieces: the multipliers on the tuning file's diagonals and the
writer that rewrites the mpc section of a copy of controller.yaml in place."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import yaml

from lpre_controller.bench.tuning import (
    DEFAULT_K_I,
    FLOW_IDX,
    PRESSURE_IDX,
    SPACE,
    SPEED_IDX,
    settings_for,
    write_tuning,
)
from lpre_controller.errors import ControllerError
from lpre_controller.registry import load_tuning, tuning_file


def test_zero_multipliers_keep_the_file_values():
    base = load_tuning("mpc")

    s = settings_for(base, [0.0] * len(SPACE))

    for key in ("q_diag", "r_diag", "k_i_diag_1_s"):
        assert s[key] == pytest.approx(base[key], rel=1e-15)
    assert s["n_p"] == base["n_p"]  # untuned fields pass through


@pytest.mark.parametrize(
    ("axis", "indices"),
    [(0, SPEED_IDX), (1, PRESSURE_IDX), (2, FLOW_IDX)],
    ids=["speeds", "pressures", "flows"],
)
def test_each_q_multiplier_scales_its_own_states(axis, indices):
    base = load_tuning("mpc")
    z = [0.0] * len(SPACE)
    z[axis] = 1.0

    q = np.array(settings_for(base, z)["q_diag"]) / np.array(base["q_diag"])

    expected = np.ones(12)
    expected[indices] = 10.0
    assert q == pytest.approx(expected)


def test_k_i_defaults_when_the_file_leaves_it_out():
    base = {k: v for k, v in load_tuning("mpc").items() if k != "k_i_diag_1_s"}

    s = settings_for(base, [0.0, 0.0, 0.0, 0.0, 1.0])

    assert s["k_i_diag_1_s"] == pytest.approx([10.0 * DEFAULT_K_I] * 5)


@pytest.fixture
def tuning_copy(tmp_path):
    path = tmp_path / "controller.yaml"
    shutil.copy(tuning_file(), path)
    return path


def test_written_weights_read_back_and_the_rest_of_the_file_stays(tuning_copy):
    before = tuning_copy.read_text()
    package_before = tuning_file().read_text()
    settings = settings_for(load_tuning("mpc", tuning_copy), [0.5, -0.25, 1.0, -1.0, 0.3])

    write_tuning(settings, tuning_copy)

    after = tuning_copy.read_text()
    for key in ("q_diag", "r_diag", "k_i_diag_1_s"):
        assert load_tuning("mpc", tuning_copy)[key] == pytest.approx(settings[key], rel=1e-5)
    changed = [(a, b) for a, b in zip(before.splitlines(), after.splitlines(), strict=True)
               if a != b]
    assert {a.split(":")[0].strip() for a, _ in changed} <= {"q_diag", "r_diag",
                                                             "k_i_diag_1_s"}
    for kind in ("pid", "lqr", "ol"):
        assert load_tuning(kind, tuning_copy) == load_tuning(kind)
    assert tuning_file().read_text() == package_before  # only the copy was written


def test_written_lists_have_one_type_each(tuning_copy):
    """Round numbers still carry a decimal point: rcl refuses [7709.05, 385452]."""
    settings = dict(load_tuning("mpc", tuning_copy), q_diag=[1000.0] * 12)

    write_tuning(settings, tuning_copy)

    mpc = yaml.safe_load(tuning_copy.read_text())["lpre_controller"]["ros__parameters"]["mpc"]
    for key in ("q_diag", "r_diag", "k_i_diag_1_s"):
        assert {type(v) for v in mpc[key]} == {float}, key


def test_a_section_without_a_tuned_field_is_refused_and_left_alone(tuning_copy):
    text = tuning_copy.read_text()
    broken = text.replace("      r_diag:", "      r_weights:", 1)  # the mpc section is first
    assert broken != text
    tuning_copy.write_text(broken)

    with pytest.raises(ControllerError, match="expected one r_diag in the mpc section, found 0"):
        write_tuning(settings_for(load_tuning("mpc"), [0.0] * len(SPACE)), tuning_copy)
    assert tuning_copy.read_text() == broken
