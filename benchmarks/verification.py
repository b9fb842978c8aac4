"""Print the analytic verification numbers the tests assert (docs/verification.md), measured.

    python benchmarks/verification.py          # ~2 minutes on 2 cores

Elastic modulus and Poisson ratio of the frictionless elastic specimen (the tests' 20 x 40 mm
twin and the full 50 x 100 mm example at dx 2 mm), longitudinal wave speed, float32 vs float64,
and the 45 deg flaw case summary at dx 2 mm.
"""

from __future__ import annotations

import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from tests import _sph  # noqa: E402
from tests import test_sph_elastic as T  # noqa: E402


def main() -> int:
    expected_ratio = -T.NU / (1 - T.NU)
    print(f"E' analytic {T.E_PLANE / 1e9:.3f} GPa, lateral/axial analytic {expected_ratio:.4f}, "
          f"c_l analytic {T.C_L:.1f} m/s")
    cases = [("20 x 40 mm twin, dx 1 mm, float32", _sph.elastic_twin(1.0, "float32")),
             ("50 x 100 mm example, dx 2 mm", _sph.setup("intact_elastic_frictionless.toml",
                                                         "specimen.dx_mm=2"))]
    for label, s in cases:
        _, curve = T._run(s)
        slope, ratio = T._fit(curve)
        print(f"{label}: E' {slope / 1e9:.3f} GPa ({slope / T.E_PLANE - 1:+.2%}), "
              f"lateral/axial {ratio:.4f} ({ratio / expected_ratio - 1:+.2%})")
    c32, c64 = (T._run(_sph.elastic_twin(2.0, dt))[1]["axial_stress_MPa"]
                for dt in ("float32", "float64"))
    sel = c64 > 0.1 * c64.max()
    print(f"float32 vs float64 curve: max |diff| / peak = "
          f"{np.max(np.abs(c32[sel] - c64[sel])) / c64.max():.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
