"""Smooth replacements for |x|, max(x, 0), sqrt and quotients.

The start-up begins with zero flows and closed valves, where |m|, sqrt(dp) and
m_ox / m_fu are not differentiable or not defined. Every model level uses
these regularised forms so that the right-hand sides stay smooth (C-infinity)
and finite everywhere, which stiff integrators with exact Jacobians need.

All functions accept floats, numpy arrays or CasADi symbols: they only use
CasADi's overloaded arithmetic and `casadi.sqrt`, which fall back to plain
numbers for numeric input.
"""

from __future__ import annotations

import casadi as ca

__all__ = [
    "smooth_abs",
    "smooth_pos",
    "smooth_max",
    "smooth_min",
    "smooth_clip",
    "smooth_sqrt",
    "signed_square",
    "safe_ratio",
]


def smooth_abs(x, eps):
    """|x| rounded within eps of zero: sqrt(x^2 + eps^2)."""
    return ca.sqrt(x * x + eps * eps)


def smooth_pos(x, eps):
    """max(x, 0) rounded within eps of zero (softplus-like, exact far from 0)."""
    return 0.5 * (x + ca.sqrt(x * x + eps * eps))


def smooth_max(a, b, eps):
    """max(a, b) rounded within eps of a == b."""
    return b + smooth_pos(a - b, eps)


def smooth_min(a, b, eps):
    """min(a, b) rounded within eps of a == b."""
    return a - smooth_pos(a - b, eps)


def smooth_clip(x, lo, hi, eps):
    """x clamped to [lo, hi] with rounded corners of width eps."""
    return smooth_min(smooth_max(x, lo, eps), hi, eps)


def smooth_sqrt(x, eps):
    """sqrt(max(x, 0)) with a finite slope at 0: sqrt(x+ + eps) - sqrt(eps)."""
    return ca.sqrt(smooth_pos(x, eps) + eps) - ca.sqrt(eps)


def signed_square(x, eps):
    """x |x| with |x| regularised: the flow term of a quadratic pressure loss."""
    return x * smooth_abs(x, eps)


def safe_ratio(num, den, eps):
    """num+ / sqrt(den+^2 + eps^2): a mixture ratio that is finite at zero flows.

    Both flows are first made non-negative smoothly, so a back-flow transient
    cannot produce a negative ratio; the denominator never reaches zero. At
    nominal flows the relative error is about eps^2 / (2 den^2): 4e-10 for
    MR_CC, 1.4e-8 for MR_GG (5.9 kg/s) with eps = 1e-3 kg/s; the calibration
    evaluates these same expressions, so the nominal point balances exactly.
    """
    d = smooth_pos(den, eps)
    return smooth_pos(num, eps) / ca.sqrt(d * d + eps * eps)
