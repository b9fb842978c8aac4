"""Calibrate against the 45 deg single-flaw sandstone test of Yang et al. (2022).

    python -m calibration.yang2022 --curve yang2022_45deg.csv [--strain-unit percent] \\
        [--fit softening_threshold,weibull_log10_k,weibull_m] [--dx-mm 2] [--iterations 30]

The specimen and the known constants are those of Tan et al. 2024, Table 1 ("Experimental (by
Yang shengqi)"): sandstone prism 50 x 100 mm (width x height, load along the height), density
2410 kg/m^3, bulk modulus 3.31 GPa, shear modulus 2.5 GPa (E ~ 6 GPa, nu 0.2), cohesion 15 MPa,
friction angle 45 deg; one pre-cut flaw 14 mm long and 2 mm wide at 45 deg from the horizontal at
the specimen centre (Tan et al. 2024, section 5.1). These are held fixed; the default fit is the
parameters neither paper gives: softening threshold and the Weibull constants k, m
(add cohesion_MPa etc. with --fit to free them).

No measured curve ships with the project: digitise Fig. 8 of Tan et al. 2024 (the Yang curve) or
the original figure of Yang et al. 2022 as described in calibration/data/README.md and pass the
file with --curve. Loading: the lab test was quasi-static (~4 MPa/min); the simulation uses the
paper's 0.2 m/s platen (--platen-speed), which is dynamic for SPH but the paper's choice. Runtime:
dx 2 mm (~1,250 particles) and ~13,000 steps per run; a forward-mode iteration costs ~40 runs:
a GPU job, or hours on a laptop CPU (docs/calibration.md, multi-fidelity note).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["YANG2022", "case", "main"]

YANG2022: dict[str, Any] = {
    "meta": {"name": "yang2022_45deg",
             "description": "Yang et al. 2022 sandstone, single 14 x 2 mm flaw at 45 deg "
                            "(Tan et al. 2024 Table 1)"},
    "specimen": {"width_mm": 50.0, "height_mm": 100.0},
    "flaws": [{"length_mm": 14.0, "width_mm": 2.0, "angle_deg": 45.0,
               "centre_mm": [25.0, 50.0]}],
    "material": {"density_kg_m3": 2410.0, "bulk_modulus_GPa": 3.31, "shear_modulus_GPa": 2.5,
                 "cohesion_MPa": 15.0, "friction_angle_deg": 45.0},
    "loading": {"platen_speed_m_s": 0.2},
}


def case(dx_mm: float = 2.0, platen_speed_m_s: float = 0.2) -> dict[str, Any]:
    """The raw case dict (missing keys take the project defaults)."""
    import copy

    c = copy.deepcopy(YANG2022)
    c["specimen"]["dx_mm"] = float(dx_mm)
    c["loading"]["platen_speed_m_s"] = float(platen_speed_m_s)
    return c


def parser(description: str = __doc__) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--curve", required=True, help="digitised curve (CSV / WebPlotDigitizer)")
    p.add_argument("--strain-unit", choices=("fraction", "percent"), default="percent",
                   help="strain unit of the digitised file (papers plot %%: default percent)")
    p.add_argument("--fit", default="softening_threshold,weibull_log10_k,weibull_m")
    p.add_argument("--dx-mm", type=float, default=2.0, help="particle spacing (2 mm)")
    p.add_argument("--platen-speed", type=float, default=0.2, help="platen speed m/s (0.2)")
    p.add_argument("--iterations", type=int, default=30)
    p.add_argument("--method", choices=("adam", "lm"), default="lm")
    p.add_argument("--sharpness", type=float, default=30.0)
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    p.add_argument("--out", default=None, help="output folder (default calibrations/<name>)")
    return p


def run(raw_case: dict[str, Any], args: argparse.Namespace) -> int:
    """Calibrate `raw_case` with the script options (shared by the experiment scripts)."""
    from calibration import cli

    out = args.out or f"calibrations/{raw_case['meta']['name']}"
    argv = ["--curve", args.curve, "--strain-unit", args.strain_unit, "--fit", args.fit,
            "--iterations", str(args.iterations), "--method", args.method,
            "--sharpness", str(args.sharpness), "--set", f'numerics.dtype="{args.dtype}"',
            # the settings these scripts were measured with (before the search, forward
            # differences and the auto window became calibrate's defaults): a search of
            # 50 x 100 mm runs is hours
            "--search", "0", "--mode", "forward", "--window", "full"]
    return cli.calibrate_case(raw_case, argv, out)


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.dtype == "float64":
        import jax

        jax.config.update("jax_enable_x64", True)
    try:
        return run(case(args.dx_mm, args.platen_speed), args)
    except (ValueError, OSError) as err:
        print(f"yang2022: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
