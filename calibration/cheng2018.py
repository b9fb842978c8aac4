"""Calibrate against the single-flaw compression test of Cheng et al. (2018).

    python -m calibration.cheng2018 --curve cheng2018_45deg.csv [--angle-deg 45] \\
        [--width-mm 50 --height-mm 100 --flaw-length-mm 14 --flaw-width-mm 2] [--dx-mm 2]

WHAT IS ASSUMED (read before use). Tan et al. 2024 cite Cheng et al. (2018) only for crack
patterns (their Table 2, flaw angles 0-75 deg) and for one experimental stress-strain curve (their
Fig. 8); the material available to this project gives neither Cheng's specimen size, flaw
geometry, rock type nor elastic constants, and we could not verify them. This script therefore
ASSUMES the geometry of the Yang test (50 x 100 mm prism, one 14 x 2 mm flaw at the centre, angle
from --angle-deg, 45 by default) and takes the Table 1 sandstone values of Tan et al. 2024
(density 2410 kg/m^3, K 3.31 GPa, G 2.5 GPa) only as the fixed elastic constants and as the
start of the strength parameters, which are all fitted by default (cohesion, friction angle,
softening threshold, Weibull k and m). Every assumed number is an option: enter the values of
the paper (specimen, flaw, moduli) when you have it, and say in any result which were assumed.

The curve: digitise it as described in calibration/data/README.md and pass it with --curve.
"""

from __future__ import annotations

import sys
from typing import Any

from calibration import yang2022

__all__ = ["case", "main", "ASSUMED"]

ASSUMED = ("specimen 50 x 100 mm, flaw 14 x 2 mm at the centre, angle 45 deg, density 2410 "
           "kg/m^3, K 3.31 GPa, G 2.5 GPa: assumed (Yang / Tan et al. 2024 Table 1 values), "
           "not taken from Cheng et al. 2018")


def case(width_mm: float = 50.0, height_mm: float = 100.0, flaw_length_mm: float = 14.0,
         flaw_width_mm: float = 2.0, angle_deg: float = 45.0, dx_mm: float = 2.0,
         density_kg_m3: float = 2410.0, bulk_GPa: float = 3.31, shear_GPa: float = 2.5,
         platen_speed_m_s: float = 0.2) -> dict[str, Any]:
    """The raw case dict; every default is an assumption (see the module docstring)."""
    return {
        "meta": {"name": f"cheng2018_{angle_deg:g}deg",
                 "description": f"Cheng et al. 2018 single flaw; ASSUMED: {ASSUMED}"},
        "specimen": {"width_mm": width_mm, "height_mm": height_mm, "dx_mm": dx_mm},
        "flaws": [{"length_mm": flaw_length_mm, "width_mm": flaw_width_mm,
                   "angle_deg": angle_deg, "centre_mm": [width_mm / 2, height_mm / 2]}],
        "material": {"density_kg_m3": density_kg_m3, "bulk_modulus_GPa": bulk_GPa,
                     "shear_modulus_GPa": shear_GPa},
        "loading": {"platen_speed_m_s": platen_speed_m_s},
    }


def main(argv: list[str] | None = None) -> int:
    p = yang2022.parser(__doc__)
    p.set_defaults(fit="cohesion_MPa,friction_angle_deg,softening_threshold,weibull_log10_k,"
                       "weibull_m")
    p.add_argument("--width-mm", type=float, default=50.0, help="ASSUMED 50")
    p.add_argument("--height-mm", type=float, default=100.0, help="ASSUMED 100")
    p.add_argument("--flaw-length-mm", type=float, default=14.0, help="ASSUMED 14")
    p.add_argument("--flaw-width-mm", type=float, default=2.0, help="ASSUMED 2")
    p.add_argument("--angle-deg", type=float, default=45.0, help="flaw angle (45)")
    p.add_argument("--density", type=float, default=2410.0, help="kg/m^3, ASSUMED 2410")
    p.add_argument("--bulk-GPa", type=float, default=3.31, help="ASSUMED 3.31")
    p.add_argument("--shear-GPa", type=float, default=2.5, help="ASSUMED 2.5")
    args = p.parse_args(argv)
    print(f"cheng2018: {ASSUMED}")
    if args.dtype == "float64":
        import jax

        jax.config.update("jax_enable_x64", True)
    try:
        raw = case(args.width_mm, args.height_mm, args.flaw_length_mm, args.flaw_width_mm,
                   args.angle_deg, args.dx_mm, args.density, args.bulk_GPa, args.shear_GPa,
                   args.platen_speed)
        return yang2022.run(raw, args)
    except (ValueError, OSError) as err:
        print(f"cheng2018: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
