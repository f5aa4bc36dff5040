"""The model report's sections along the throttle line."""

from __future__ import annotations

import numpy as np
import pytest

from lpre_controller.bench.model_report import throttle_sections


def test_nominal_level_gives_the_nominal_sections():
    assert throttle_sections(1.0) == pytest.approx(np.ones(5), abs=1e-6)


def test_a_level_the_preprocessor_refuses_falls_back_to_the_throttle_line():
    u = throttle_sections(1.3)  # A_VGH beyond full opening

    assert u == pytest.approx(1.0 + 0.3 * np.array([2.0, 2.0, 2.5, 2.0, 0.3]))
