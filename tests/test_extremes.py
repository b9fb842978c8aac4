"""Fast subset of benchmarks/extremes.py: a handful of parameter-space corners on the tiny
10 x 20 mm specimen at dx 2 mm (50 particles), float32, each one change from the default case.

Every corner must finish without NaN and without tripping a guard, stay quasi-static after the
ramp (kinetic energy below the external work), keep particle speeds far below the P-wave speed,
and (one corner, forward mode) give finite gradients of the mean stress w.r.t. cohesion and
Weibull m. The corners share one compiled chunk (Params change, Model does not).
"""

from __future__ import annotations

import pytest

from tests._benchmarks import load

E = load("extremes")
BASE = [s if not s.startswith("specimen.dx_mm=") else "specimen.dx_mm=2" for s in E.BASE]
C_L = 1660.3  # m/s, default rock


@pytest.mark.parametrize(
    "name, grad",
    [
        ("cohesion 0.1 MPa", True),
        ("cohesion 100 MPa", False),
        ("softening 1e-6", False),
        ("log10 k 100", False),
        ("weibull m 100", False),
        ("friction 1", False),
        ("speed x10", False),
    ],
)
def test_corner_is_stable(name, grad):
    row = E.run_corner(name, E.CORNERS[name], BASE, grad=grad)
    assert row["finished"] and not row["nan"] and row["guard"] == "", row["guard_message"]
    assert row["energy"] < 1.0, row
    assert row["vmax_m_s"] < 0.05 * C_L, row
    assert row["peak_MPa"] > 0
    if grad:
        assert row["grad_ok"], row
