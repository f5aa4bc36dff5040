"""The tuner's pieces: the search space of each controller (z = 0 is the tuning
file), the writer that rewrites one controller's section of a copy of
controller.yaml in place, and the refusal of a controller it cannot tune."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from lpre_controller.bench.tuning import (
    DEFAULT_K_I,
    FLOW_IDX,
    PRESSURE_IDX,
    SPACES,
    SPEED_IDX,
    search_space,
    settings_for,
    write_tuning,
)
from lpre_controller.errors import ControllerError
from lpre_controller.registry import build_controller, load_tuning, settings_class, tuning_file

ROOT = Path(__file__).resolve().parents[3]
KINDS = ["mpc", "pid", "lqr"]


def _zero(kind):
    return [0.0] * len(search_space(kind).bounds)


@pytest.mark.parametrize("kind", KINDS)
def test_zero_multipliers_give_the_file_settings(kind):
    base = load_tuning(kind)

    s = settings_for(kind, base, _zero(kind))

    assert s.keys() == base.keys()
    for key in search_space(kind).keys:
        assert s[key] == pytest.approx(base[key], rel=1e-15)
    cls = settings_class(kind)
    assert cls.from_dict(s) == cls.from_dict(base)


def test_every_tunable_kind_has_a_space_with_named_bounds():
    assert sorted(k.value for k in SPACES) == sorted(KINDS)
    for space in SPACES.values():
        assert len(space.names) == len(space.bounds)
        assert all(lo < 0.0 < hi for lo, hi in space.bounds)


@pytest.mark.parametrize("kind", ["mpc", "lqr"])
@pytest.mark.parametrize(
    ("axis", "indices"),
    [(0, SPEED_IDX), (1, PRESSURE_IDX), (2, FLOW_IDX)],
    ids=["speeds", "pressures", "flows"],
)
def test_each_q_multiplier_scales_its_own_states(kind, axis, indices):
    base = load_tuning(kind)
    z = _zero(kind)
    z[axis] = 1.0

    q = np.array(settings_for(kind, base, z)["q_diag"]) / np.array(base["q_diag"])

    expected = np.ones(12)
    expected[indices] = 10.0
    assert q == pytest.approx(expected)


@pytest.mark.parametrize("loop", range(4))
def test_each_pid_multiplier_scales_its_own_loop(loop):
    base = load_tuning("pid")
    z = _zero("pid")
    z[loop] = 1.0
    z[4 + loop] = -1.0

    s = settings_for("pid", base, z)

    gain = np.array(s["loop_gain"]) / np.array(base["loop_gain"])
    ti = np.array(s["ti_s"]) / np.array(base["ti_s"])
    assert gain == pytest.approx(np.where(np.arange(4) == loop, 10.0, 1.0))
    assert ti == pytest.approx(np.where(np.arange(4) == loop, 0.1, 1.0))


def test_mpc_k_i_defaults_when_the_file_leaves_it_out():
    base = {k: v for k, v in load_tuning("mpc").items() if k != "k_i_diag_1_s"}

    s = settings_for("mpc", base, [0.0, 0.0, 0.0, 0.0, 1.0])

    assert s["k_i_diag_1_s"] == pytest.approx([10.0 * DEFAULT_K_I] * 5)


@pytest.mark.parametrize(
    ("kind", "z", "match"),
    [("ol", [0.0], "cannot tune controller 'ol'; tunable: mpc, pid, lqr"),
     ("foo", [0.0], "cannot tune controller 'foo'; tunable: mpc, pid, lqr"),
     ("pid", [0.0] * 5, "pid: expected 8 multipliers, got 5")],
    ids=["open-loop", "unknown", "wrong-length"],
)
def test_what_the_tuner_cannot_tune_is_refused(kind, z, match):
    with pytest.raises(ControllerError, match=match):
        settings_for(kind, {}, z)


def test_the_script_refuses_an_unknown_controller_with_one_line():
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "tune.py"), "--controller",
                          "foo"], capture_output=True, text=True, timeout=120, check=False)

    assert out.returncode == 2
    assert out.stdout == ""
    assert out.stderr.splitlines() == ["cannot tune controller 'foo'; tunable: mpc, pid, lqr"]


@pytest.fixture
def tuning_copy(tmp_path):
    path = tmp_path / "controller.yaml"
    shutil.copy(tuning_file(), path)
    return path


@pytest.mark.parametrize("kind", KINDS)
def test_written_settings_read_back_and_the_rest_of_the_file_stays(kind, tuning_copy):
    before = tuning_copy.read_text()
    package_before = tuning_file().read_text()
    z = [0.3 * (-1) ** i for i in range(len(search_space(kind).bounds))]
    settings = settings_for(kind, load_tuning(kind, tuning_copy), z)

    write_tuning(kind, settings, tuning_copy)

    after = tuning_copy.read_text()
    keys = search_space(kind).keys
    for key in keys:
        assert load_tuning(kind, tuning_copy)[key] == pytest.approx(settings[key], rel=1e-5)
    changed = [(a, b) for a, b in zip(before.splitlines(), after.splitlines(), strict=True)
               if a != b]
    assert changed
    assert {a.split(":")[0].strip() for a, _ in changed} <= set(keys)
    for other in {"mpc", "pid", "lqr", "ol"} - {kind}:
        assert load_tuning(other, tuning_copy) == load_tuning(other)
    build_controller(kind, load_tuning(kind, tuning_copy))  # still a valid section
    assert tuning_file().read_text() == package_before  # only the copy was written


@pytest.mark.parametrize("kind", KINDS)
def test_written_lists_have_one_type_each(kind, tuning_copy):
    """Round numbers still carry a decimal point: rcl refuses [7709.05, 385452]."""
    keys = search_space(kind).keys
    settings = dict(load_tuning(kind, tuning_copy),
                    **{k: [1000.0] * len(load_tuning(kind)[k]) for k in keys})

    write_tuning(kind, settings, tuning_copy)

    section = yaml.safe_load(tuning_copy.read_text())["lpre_controller"]["ros__parameters"][kind]
    for key in keys:
        assert {type(v) for v in section[key]} == {float}, key


def test_a_section_without_a_tuned_field_is_refused_and_left_alone(tuning_copy):
    text = tuning_copy.read_text()
    broken = text.replace("      r_diag:", "      r_weights:", 1)  # the mpc section is first
    assert broken != text
    tuning_copy.write_text(broken)

    with pytest.raises(ControllerError, match="expected one r_diag in the mpc section, found 0"):
        write_tuning("mpc", settings_for("mpc", load_tuning("mpc"), _zero("mpc")), tuning_copy)
    assert tuning_copy.read_text() == broken
