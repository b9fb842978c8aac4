"""Command line: `rocksph run | case | plot | export | calibrate | study`.

Units at this boundary: mm, MPa, GPa, degrees, m/s; strains as fractions; stress and strain of
the curve compression positive. Errors in a case or option are reported as one line naming the
field and the allowed range (exit status 2), never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

__all__ = ["main"]

EPILOG = """units: case keys carry their unit in the name (width_mm, cohesion_MPa,
bulk_modulus_GPa, angle_deg, platen_speed_m_s); strains are fractions; curve outputs are
compression positive (MPa). Examples:
  rocksph run                                  # default case: 45 deg flaw, dx 1 mm
  rocksph run examples/single_flaw_30deg.toml --set specimen.dx_mm=2 --out runs/f30
  rocksph case --set material.cohesion_MPa=20  # print the resolved case
  rocksph plot runs/f30/run.h5                 # redraw every figure"""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit status 2) instead of usage + error."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _enable_x64_if_needed(case: dict) -> None:
    if case["numerics"]["dtype"] == "float64":
        import jax

        jax.config.update("jax_enable_x64", True)


def _save_every(args) -> float | None:
    """--save-every (or $ROCKSPH_SAVE_EVERY_S), checked before anything is built or run."""
    from rocksph_jax.run import pipeline

    if args.save_every is not None and not args.save_every >= 0:
        raise ValueError(f"--save-every = {args.save_every!r} is out of range: allowed [0, inf) "
                         "seconds")
    pipeline.save_interval(args.save_every)
    return args.save_every


def _load_case(args) -> dict:
    """The resolved case of CASE.toml + --set; with --dxf the drawing supplies the specimen
    outline and the flaws (every other key from the case and --set)."""
    from rocksph_jax.case import config

    case = config.load_case(args.case, args.set or [])
    if getattr(args, "dxf", None):
        from rocksph_jax.case import dxf

        if any(s.split("=", 1)[0].strip().startswith("flaws") for s in args.set or []):
            raise ValueError("--set flaws...: not allowed with --dxf (the drawing's FLAWS layer "
                             "sets the flaws; edit the drawing or write its case with "
                             "`python -m rocksph_jax.case.dxf`)")
        case = config.resolve_case(dxf.case_from_dxf(args.dxf, base=case))
    return case


def _cmd_case(args) -> int:
    from rocksph_jax.case import config

    case = _load_case(args)
    if not args.no_build:
        config.build(case)  # validate everything, geometry included
    sys.stdout.write(config.case_to_toml(case))
    return 0


def _print_summary(res) -> None:
    from rocksph_jax.report.metrics import QUASI_STATIC_KE_FRACTION

    s = res.summary
    print(
        f"particles {res.n_particles}, steps {res.n_steps}, wall {res.wall_s:.1f} s "
        f"({res.n_particles * res.n_steps / max(res.wall_s, 1e-9):.3g} particle-steps/s)"
    )
    print(
        f"peak stress {s['peak_stress_MPa']:.2f} MPa at axial strain {s['peak_strain']:.5f}; "
        f"pre-peak modulus {s['modulus_GPa']:.3f} GPa; final stress "
        f"{s['final_stress_MPa']:.2f} MPa"
    )
    if "crack_initiation_stress_MPa" in s:
        print(
            f"first failed particle ({s.get('first_failure_mode')}) by strain "
            f"{s['crack_initiation_strain']:.5f} (stress {s['crack_initiation_stress_MPa']:.2f} "
            "MPa)"
        )

    def mpa(k: str) -> str:
        return "-" if s.get(k) is None else f"{s[k]:.2f} MPa"

    if "ucs_MPa" in s:
        print(f"UCS {mpa('ucs_MPa')}, sigma_ci {mpa('crack_initiation_MPa')}, sigma_cd "
              f"{mpa('crack_damage_MPa')}, residual {mpa('residual_strength_MPa')}; E50 "
              f"tangent {s['tangent_modulus_50_GPa']:.3f} GPa, Poisson's ratio (plane strain) "
              f"{s['poisson_ratio_50']:.3f}; all in summary.json")
    if s.get("max_ke_over_work_pre_peak") is not None:
        ke = 100 * s["max_ke_over_work_pre_peak"]
        line = f"kinetic energy before the peak: at most {ke:.1f} % of the platens' work"
        if s.get("quasi_static") is False:
            line += (f" (above {100 * QUASI_STATIC_KE_FRACTION:g} %: inertia adds to the peak at "
                     "this platen speed; docs/rate.md)")
        print(line)
    print(f"outputs in {res.out_dir}/: " + ", ".join(p.name for p in res.files))


def _cmd_run(args) -> int:
    from rocksph_jax.case import config
    from rocksph_jax.run import pipeline

    if args.snapshots < 0:
        raise ValueError(f"--snapshots = {args.snapshots} is out of range: allowed [0, inf) "
                         "(0 keeps only the final state)")
    save_every = _save_every(args)
    if args.restart:
        if args.case or args.set or args.dxf:
            raise ValueError("--restart continues the case stored in the run file: allowed "
                             "without CASE.toml and --set (and without --dxf; start a new run "
                             "to change the case)")
        _enable_x64_if_needed(pipeline.run_file_case(args.restart))
        res = pipeline.resume_run(
            args.restart, args.out, progress=not args.quiet, snapshots=args.snapshots,
            save_every_s=save_every, figures=not args.no_figures,
        )
        print(f"continued {args.restart} from step {res.n_steps_before} to step "
              f"{res.n_steps_before + res.n_steps}")
    else:
        case = _load_case(args)
        _enable_x64_if_needed(case)
        setup = config.build(case)
        out = args.out or f"runs/{case['meta']['name']}"
        print(
            f"case '{case['meta']['name']}': {setup.particles.n} particles, dx "
            f"{case['specimen']['dx_mm']} mm, {setup.n_steps} steps of {setup.dt_s:.3e} s to "
            f"axial strain {case['loading']['final_strain']}; outputs -> {out}/"
        )
        res = pipeline.run_case(setup, out, progress=not args.quiet, snapshots=args.snapshots,
                                save_every_s=save_every, figures=not args.no_figures)
    _print_summary(res)
    return 0


def _cmd_plot(args) -> int:
    from rocksph_jax import io
    from rocksph_jax.report import figures as plotting

    exp = None
    if args.curve:  # the cheap check first
        exp = io.read_experimental_curve(args.curve, args.strain_unit)
    run = io.read_run(args.run)
    out = args.out or str(Path(args.run).parent)
    for p in plotting.plot_run(run, out, experimental=exp):
        print(p)
    return 0


def _cmd_export(args) -> int:
    from rocksph_jax import io

    for p in io.export_vtk(io.read_run(args.run), args.out or str(Path(args.run).parent)):
        print(p)
    return 0


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="rocksph",
        description="Differentiable SPH for uniaxial compression of flawed rock.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    from rocksph_jax import __version__

    p.add_argument("--version", action="version", version=f"rocksph_jax {__version__}")
    p.add_argument("--no-compile-cache", action="store_true",
                   help="do not use JAX's persistent compilation cache (default: on, in "
                   "$ROCKSPH_COMPILE_CACHE_DIR or ~/.cache/rocksph_jax/xla; env "
                   "ROCKSPH_COMPILE_CACHE=off also turns it off)")
    p.add_argument("--strict-math", action="store_true",
                   help="compile the solver's arithmetic in strict IEEE order (default: XLA may "
                   "reorder sums and fuse multiply-adds: on a CPU 1.1-1.7x faster runs, 1.6-1.9x "
                   "faster Jacobians; NaN, inf and division stay exact; env "
                   "ROCKSPH_REASSOCIATE=off does the same)")
    sub = p.add_subparsers(dest="command", required=True)

    def case_args(sp):
        sp.add_argument("case", nargs="?", help="case TOML file (default: the built-in case)")
        sp.add_argument(
            "--set",
            action="append",
            metavar="SECTION.KEY=VALUE",
            help="override a case key, e.g. material.cohesion_MPa=20 (repeatable)",
        )
        sp.add_argument(
            "--dxf",
            metavar="DRAWING.dxf",
            help="specimen outline (layer SPECIMEN) and flaws (layer FLAWS) from a DXF drawing, "
            "in its $INSUNITS (mm by default); other keys from CASE.toml / --set (docs/cad.md)",
        )

    r = sub.add_parser(
        "run",
        help="run a case; writes CSV, HDF5 and figures",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    case_args(r)
    r.add_argument("--out", help="output folder (default runs/<case name>)")
    r.add_argument("--snapshots", type=int, default=12, help="particle snapshots to keep")
    r.add_argument("--restart", metavar="RUN.h5", help="continue the run stored in RUN.h5")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--no-figures", action="store_true", help="write the data files only")
    r.add_argument(
        "--save-every",
        type=float,
        metavar="SECONDS",
        help="rewrite run.h5 at most this often during the run (default: env "
        "ROCKSPH_SAVE_EVERY_S or 30; 0 = after every chunk)",
    )
    r.set_defaults(func=_cmd_run)

    c = sub.add_parser("case", help="print the fully resolved case as TOML")
    case_args(c)
    c.add_argument("--no-build", action="store_true", help="skip the geometry checks")
    c.set_defaults(func=_cmd_case)

    pl = sub.add_parser("plot", help="redraw every figure of a run file")
    pl.add_argument("run", help="RUN.h5 written by `rocksph run`")
    pl.add_argument("--out", help="folder for the figures (default: beside the run file)")
    pl.add_argument("--curve", help="experimental curve CSV to overlay (strain, stress MPa)")
    pl.add_argument("--strain-unit", choices=("fraction", "percent"), default="fraction")
    pl.set_defaults(func=_cmd_plot)

    e_help = ("write every snapshot as an XML .vtu file plus a .pvd time series (ParaView, "
              "pyvista, meshio); run.h5 itself opens in ParaView 5.12+ as VTKHDF")
    e = sub.add_parser("export", help=e_help, description=e_help + ". Fields (SI, stress "
                       "tension positive): displacement, velocity, stress, von_mises, damage, "
                       "plastic_strain, fail_mode.")
    e.add_argument("run", help="RUN.h5")
    e.add_argument("--out", help="folder (default: beside the run file)")
    e.set_defaults(func=_cmd_export)

    from rocksph_jax.studies.cli import add_parser as add_study_parser

    try:  # calibration needs optax (a dependency of the package; absent in a bare checkout)
        from calibration.cli import add_parser as add_calibration_parser
    except ImportError:
        add_calibration_parser = None
    if add_calibration_parser is not None:
        add_calibration_parser(sub)
    add_study_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    from rocksph_jax import compile_cache

    words = sys.argv[1:] if argv is None else argv
    if "--strict-math" in words:  # read when the solver's functions are wrapped (at import)
        os.environ["ROCKSPH_REASSOCIATE"] = "off"
    if "--no-compile-cache" not in words:
        compile_cache.quiet_xla_logs()  # before JAX loads (the subcommand parsers load it)
    args = _parser().parse_args(argv)
    if not args.no_compile_cache:
        compile_cache.enable()
    from rocksph_jax.run.chunks import SimulationError
    from rocksph_jax.run.signals import Interrupted

    def one_line(err: BaseException) -> str:
        return " ".join(str(err).split()) or type(err).__name__

    try:
        return int(args.func(args) or 0)
    except (ValueError, OSError) as err:  # bad input; OSError: unreadable / unwritable paths
        if isinstance(err, OSError) and err.filename is not None:
            msg = f"{err.filename}: {err.strerror or one_line(err)}"
        else:
            msg = one_line(err)
        print(f"rocksph {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except SimulationError as err:
        print(f"rocksph {args.command}: simulation stopped ({err.kind}): {one_line(err)}; the "
              "run file keeps the last good state", file=sys.stderr)
        return 3
    except (Interrupted, KeyboardInterrupt) as err:
        if args.command == "study":
            print(f"rocksph study: interrupted ({one_line(err)}); every point with a result is "
                  "kept: run the same `rocksph study` command again to continue",
                  file=sys.stderr)
            return 130
        if args.command == "calibrate":
            print(f"rocksph calibrate: interrupted ({one_line(err)}); a fit is not resumed "
                  "from the middle: run the same `rocksph calibrate` command again",
                  file=sys.stderr)
            return 130
        run_file = getattr(err, "run_file", None) or "RUN.h5"
        print(
            f"rocksph {args.command}: interrupted ({one_line(err)}); continue with: rocksph "
            f"run --restart {run_file}",
            file=sys.stderr,
        )
        return 130


if __name__ == "__main__":
    sys.exit(main())
