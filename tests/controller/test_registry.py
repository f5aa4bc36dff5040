"""The controller registry and its tuning file."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lpre_controller.errors import ControllerError
from lpre_controller.registry import (
    ControllerKind,
    build_controller,
    load_tuning,
    settings_class,
    tuning_file,
)


@pytest.mark.parametrize("kind", [k.value for k in ControllerKind])
def test_every_controller_builds_from_the_tuning_file_and_steps(kind):
    tuning = load_tuning(kind)
    settings = settings_class(kind).from_dict(tuning)
    names = {f.name for f in dataclasses.fields(settings)}
    assert set(tuning) <= names  # no unknown key in the file
    ctrl = build_controller(kind)
    ctrl.reset(np.ones(12), np.ones(5), np.ones(5))
    u, status = ctrl.step(np.ones(12), 1.5)
    assert u.shape == (5,) and np.all(np.isfinite(u))
    assert np.allclose(u, 1.0, atol=1e-6)  # at the reference it holds the reference
    assert status.solve_time_ms >= 0.0


def test_tuning_file_is_the_one_the_package_ships():
    assert tuning_file().is_file()
    assert tuning_file().name == "controller.yaml"


@pytest.mark.parametrize(
    "kind, content, match",
    [
        ("fuzzy", None, "unknown controller 'fuzzy'"),
        ("mpc", "lpre_controller: [1, 2", "cannot read the mpc tuning"),
        ("mpc", "other_node:\n  ros__parameters: {}\n", "cannot read the mpc tuning"),
        ("pid", "lpre_controller:\n  ros__parameters:\n    pid: 3\n", "must be a mapping"),
    ],
    ids=["unknown-kind", "bad-yaml", "wrong-node", "not-a-mapping"],
)
def test_bad_tuning_input_is_refused(tmp_path, kind, content, match):
    path = None
    if content is not None:
        path = tmp_path / "t.yaml"
        path.write_text(content)
    with pytest.raises(ControllerError, match=match):
        load_tuning(kind, path)


def test_tuning_file_lists_have_one_type_each():
    """rcl's --params-file parser refuses a sequence mixing integers and doubles
    (`[7709.05, 385452]`), which the controller node would die on at start."""
    import yaml

    doc = yaml.safe_load(tuning_file().read_text())

    def lists(node, path=""):
        if isinstance(node, dict):
            for k, v in node.items():
                yield from lists(v, f"{path}/{k}")
        elif isinstance(node, list):
            yield path, node

    found = list(lists(doc))
    assert any(p.endswith("/q_diag") for p, _ in found)
    for path, values in found:
        assert len({type(v) for v in values}) == 1, f"{path} mixes types: {values}"


def test_the_estimator_switch_wraps_the_controller_with_the_sensors_sigmas():
    from lpre_controller.estimation import EstimatingController, SteadyStateKalman
    from lpre_plant.model.sensors import SensorSpec

    assert not isinstance(build_controller("lqr"), EstimatingController)
    noisy = SensorSpec.bench_class()
    ctrl = build_controller("lqr", estimator="kalman", sensors=noisy)
    assert isinstance(ctrl, EstimatingController)
    ctrl.reset(np.ones(12), np.ones(5), np.ones(5))
    est = ctrl.estimator
    assert isinstance(est, SteadyStateKalman)
    # noisier sensors, smaller gain on the measurement: the filter took R from the spec
    ideal = build_controller("lqr", estimator="kalman")
    ideal.reset(np.ones(12), np.ones(5), np.ones(5))
    assert np.all(np.diag(est.gain)[:12] < np.diag(ideal.estimator.gain)[:12])
    u, _ = ctrl.step(np.ones(12), 1.5)
    assert np.allclose(u, 1.0, atol=1e-6)


@pytest.mark.parametrize(("kw", "match"), [
    ({"estimator": "ekf"}, "estimator: expected 'none' or 'kalman'"),
    ({"estimator": "kalman", "sensors": {"preset": "bench_class"}}, "sensors: expected a "
     "SensorSpec"),
])
def test_a_bad_estimator_or_sensors_is_refused(kw, match):
    with pytest.raises(ControllerError, match=match):
        build_controller("pid", **kw)
