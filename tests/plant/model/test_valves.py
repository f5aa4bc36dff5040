"""The valve characteristics' inverse (lpre_plant.model.valves): the ball valve's angle is
the root of its characteristic to the last bits (checked against a 40-digit bisection),
one command (a 5-vector, on Python floats) and a batch (N x 5, numpy) give the same
angles, section(angle(u)) is u over [0, u_max], and bad sections are refused alike."""

from __future__ import annotations

import decimal
import math
import struct
from decimal import Decimal

import numpy as np
import pytest

from lpre_plant.errors import ModelError
from lpre_plant.model import valves
from lpre_plant.model.valves import (
    VALVE_SPECS,
    angle,
    angles_from_sections,
    section,
    section_max,
)

BALL = [i for i, s in enumerate(VALVE_SPECS) if s.kind == "ball"]
# Openings a = A/A_max of the ball valve: log-spaced down to 1e-300 (the triple root
# at 0, where the old iteration stopped short below 1e-102) and linear over [0, 1].
OPENINGS = np.unique(np.r_[np.geomspace(1e-300, 1e-3, 120), np.geomspace(1e-3, 1.0, 300),
                           np.linspace(0.0, 1.0, 301)])

# --- a reference: the root of f(x) = x - sin(pi x)/pi = a in 40-digit decimals ------

_CTX = decimal.Context(prec=40)
_PI = Decimal(math.pi)  # the characteristic's pi is math.pi (section() uses it)


def _f_exact(x: float) -> Decimal:
    """f(x) from its Taylor series in 40 digits: no cancellation at small x, and the
    terms' largest (pi^2/6 at x = 1) is ~1, so 40 digits leave 35 in the sum."""
    with decimal.localcontext(_CTX):
        xd = Decimal(x)
        y = (_PI * xd) ** 2
        term = xd * y / 6
        total = term
        k = 1
        while abs(term) > total * Decimal("1e-38"):
            term = -term * y / ((2 * k + 2) * (2 * k + 3))
            total += term
            k += 1
        return total


def _bits(x: float) -> int:  # non-negative doubles sort like their bit patterns
    return struct.unpack("<q", struct.pack("<d", x))[0]


def _double(i: int) -> float:
    return struct.unpack("<d", struct.pack("<q", i))[0]


def _ball_root(a: float, near: float) -> float:
    """The double nearest the exact root: bisection over the doubles of [0, 1], from a
    bracket of 4096 doubles around `near` when it brackets the root (else all of them)."""
    if a == 0.0:
        return 0.0
    target = Decimal(a)
    lo, hi = max(0, _bits(near) - 4096), min(_bits(1.0), _bits(near) + 4096)
    if not _f_exact(_double(lo)) <= target <= _f_exact(_double(hi)):
        lo, hi = 0, _bits(1.0)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if _f_exact(_double(mid)) <= target:
            lo = mid
        else:
            hi = mid
    below, above = _double(lo), _double(hi)
    return below if target - _f_exact(below) <= _f_exact(above) - target else above


def _ulps(x: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """|x - ref| in units of the last place of ref (of the smallest normal at 0)."""
    ref = np.asarray(ref, dtype=float)
    return np.abs(x - ref) / np.spacing(np.maximum(np.abs(ref), np.finfo(float).tiny))


@pytest.fixture(scope="module")
def ball_reference():
    """(sections u of the first ball valve, reference angles) over OPENINGS, the
    reference from a = u / u_max as the code forms it."""
    spec = VALVE_SPECS[BALL[0]]
    u = OPENINGS * spec.u_max
    a = np.minimum(u / spec.u_max, 1.0)
    x = np.array([_ball_root(ai, valves._ball_inverse(ai)) for ai in a])
    return u, x * spec.alpha_max_rad


def _commands(u_ball: np.ndarray) -> np.ndarray:
    """(N, 5) commands: both ball valves at u_ball, the others at their nominal u = 1."""
    u = np.ones((len(u_ball), len(VALVE_SPECS)))
    u[:, BALL] = u_ball[:, None]
    return u


def test_ball_angle_is_the_root_to_the_last_bits(ball_reference):
    u, ref = ball_reference
    one = np.array([angles_from_sections(row) for row in _commands(u)])  # 1-D path
    batch = angles_from_sections(_commands(u))  # numpy path
    for got in (one, batch):
        for i in BALL:
            # 2 ulp: f's rounding near x = 0.4 (series/direct switch) and the product
            # with alpha_max; the old iteration was up to ~130 ulp off near x = 0.05
            assert np.max(_ulps(got[:, i], ref)) <= 2.0
    assert one[-1, BALL[0]] == VALVE_SPECS[BALL[0]].alpha_max_rad  # u = u_max: full stroke
    assert one[0, BALL[0]] == 0.0  # u = 0: closed


def test_ball_newton_needs_six_steps_at_most():
    a = np.r_[np.geomspace(1e-300, 1.0, 3000), np.linspace(0.0, 1.0, 3001)]
    capped = [valves._ball_inverse(ai, max_steps=6) for ai in a]
    assert capped == [valves._ball_inverse(ai) for ai in a]
    # and 5 would not do: the count is the bound, not a margin
    assert [valves._ball_inverse(ai, max_steps=5) for ai in a] != capped


def test_one_command_and_a_batch_give_the_same_angles():
    rng = np.random.default_rng(7)
    u = rng.uniform(0.0, 1.0, (400, 5)) ** 3 * section_max()  # many near 0 as well
    u[:5] = section_max()  # full opening
    u[5:10] = 0.0
    one = np.array([angles_from_sections(row) for row in u])
    batch = angles_from_sections(u)
    # a few ulp only where np.sin / np.arccos / power on arrays differ from libm's
    assert np.max(_ulps(one, batch)) <= 2.0
    assert one.shape == (400, 5) and angles_from_sections(u[0]).shape == (5,)
    per_valve = np.stack([angle(s, u[:, i]) for i, s in enumerate(VALVE_SPECS)], axis=-1)
    np.testing.assert_array_equal(batch, per_valve)


@pytest.mark.parametrize("i", range(len(VALVE_SPECS)), ids=[s.name for s in VALVE_SPECS])
def test_section_of_angle_is_the_section(i):
    spec = VALVE_SPECS[i]
    a = np.unique(np.r_[np.geomspace(1e-12, 1.0, 400), np.linspace(0.0, 1.0, 401)])
    u = a * spec.u_max
    cmds = np.ones((len(u), len(VALVE_SPECS)))
    cmds[:, i] = u
    alpha = np.array([angles_from_sections(row)[i] for row in cmds])
    back = np.asarray(section(spec, alpha), dtype=float).ravel()
    # section() rounds on its own near 0 (1 - cos, 2 phi - sin 2 phi lose digits
    # there): 1e-15 of u_max absolute; relative 1e-12 wherever it is that accurate
    assert np.all(np.abs(back - u) <= 1e-12 * u + 1e-15 * spec.u_max)
    big = a >= 1e-3
    assert np.all(np.abs(back[big] - u[big]) <= 1e-12 * u[big])
    # full opening: the full stroke (the hot-gas law's closed form lands 1 ulp short)
    assert alpha[-1] == pytest.approx(spec.alpha_max_rad, rel=3e-16)
    assert back[-1] == pytest.approx(spec.u_max, rel=1e-15)
    assert np.all(np.diff(alpha) > 0.0)


def test_bad_sections_are_refused_alike_for_one_command_and_a_batch():
    u_max = section_max()
    for bad, clamp, match in [
        (np.r_[1.0, np.nan, 1.0, 1.0, 1.0], False, "valve VCO: section must be finite"),
        (np.r_[1.0, 1.0, 1.0, np.inf, 1.0], True, "valve sections must be finite"),
        (np.r_[1.0, 1.0, u_max[2] * 1.01, 1.0, 1.0], False, "valve VGH: section .* outside"),
        (np.r_[1.0, 1.0, 1.0, 1.0, -1e-9], False, "valve VGC: section .* outside"),
    ]:
        for u in (bad, bad[None, :]):
            with pytest.raises(ModelError, match=match):
                angles_from_sections(u, clamp=clamp)
    with pytest.raises(ModelError, match="expected 5 valve sections, got 4"):
        angles_from_sections(np.ones(4))
    # rounding just outside [0, u_max] is accepted; clamp saturates at the strokes
    edge = angles_from_sections(np.r_[-5e-13, u_max[1] + 5e-13, 1.0, 1.0, 1.0])
    assert edge[0] == 0.0 and edge[1] == VALVE_SPECS[1].alpha_max_rad
    clamped = angles_from_sections(np.r_[-0.5, 1.0, 10.0, 1.0, 1e9], clamp=True)
    assert clamped[0] == 0.0 and clamped[2] == VALVE_SPECS[2].alpha_max_rad
    assert clamped[4] == pytest.approx(VALVE_SPECS[4].alpha_max_rad, rel=3e-16)
    np.testing.assert_array_equal(clamped[[1, 3]], angles_from_sections(np.ones(5))[[1, 3]])
