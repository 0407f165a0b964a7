"""The re-plan's Gauss-Newton with soft rows (fishocp.control.replan.GaussNewton) against the
analytic minimiser of ½(w - 2)² + ρ max(w - 1, 0) over w <= 1 + s_max: w = 2 - ρ, clipped
to [1, 1 + s_max] (an exact ℓ∞ penalty: no breach once ρ exceeds the multiplier, 1)."""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from fishocp.control.replan import GaussNewton


def solve(rho, s_max, soft=True, lin=True):
    w, p = ca.SX.sym("w"), ca.SX.sym("p")
    g = w if lin else w + 0.1 * w ** 3        # a nonlinear row: the bound moved to match
    gn = GaussNewton(w, p, w - 2.0, g, [0 if soft else -1], [s_max] if soft else [],
                     [rho] if soft else [])
    ub = 1.0 if lin else 1.1
    z, status, _ = gn.solve(np.zeros(1), np.zeros(1), np.array([-10.0]), np.array([10.0]),
                            np.array([-math.inf]), np.array([ub]), math.inf)
    return float(z[0]), status, gn.breach


@pytest.mark.parametrize("rho, s_max, expected", [
    (5.0, 0.5, 1.0),        # above the multiplier (1): the soft bound is kept exactly
    (0.8, 0.5, 1.2),        # below it: broken by 1 - ρ, the least that pays
    (0.1, 0.5, 1.5),        # cheaper still: up to the hard outer bound, never past it
])
def test_a_soft_row_is_broken_only_as_far_as_it_pays(rho, s_max, expected):
    w, status, breach = solve(rho, s_max)
    assert status in ("converged", "max_iterations")
    # three Gauss-Newton steps of an exact quadratic: the QP's own accuracy
    assert w == pytest.approx(expected, abs=1e-6)
    assert breach[0] == pytest.approx(expected - 1.0, abs=1e-6)


def test_a_hard_row_is_kept():
    w, status, breach = solve(0.0, 0.0, soft=False)
    assert w == pytest.approx(1.0, abs=1e-6) and len(breach) == 0


def test_a_nonlinear_soft_row(monkeypatch):
    """w + 0.1 w³ <= 1.1 is w <= 1 exactly.  ρ = 0.5 is below the multiplier there (1 / 1.3,
    the row's slope): the row is broken where d/dw of ½(w-2)² equals ρ times that slope,
    w - 2 + 0.5 (1 + 0.3 w²) = 0; the hard outer bound (row 1.6) is not reached.  The
    method's fixed point (a re-plan stops after GN_MAX_STEPS, 3), to the stopping rule's
    accuracy: a relative change of the merit below GN_RTOL (1e-4, the merit ~0.3, its
    curvature ~1) leaves w within sqrt(2 · 1e-4 · 0.3) ≈ 0.008 of the minimiser."""
    import fishocp.control.replan as rp

    monkeypatch.setattr(rp, "GN_MAX_STEPS", 50)
    w, status, breach = solve(0.5, 0.5, lin=False)
    root = [r.real for r in np.roots([0.15, 1.0, -1.5]) if r.real > 0][0]
    assert status == "converged"
    assert w == pytest.approx(root, abs=0.008)
    assert breach[0] == pytest.approx(w + 0.1 * w ** 3 - 1.1, abs=1e-9)
