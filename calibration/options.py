"""The options of `rocksph calibrate`: the argparse definitions, their range checks and the
parsers of the structured ones (`--bounds`, `--weight`, `--joint`); `calibration.cli` runs them."""

from __future__ import annotations

import argparse
import math

from calibration import ensemble_cli, scan

__all__ = ["DEFAULT_SHARPNESS", "DEFAULT_WINDOW", "DEFAULT_POST_DROP", "DEFAULT_MULTI_START",
           "DEFAULT_ITERATIONS", "DEFAULT_SCREEN", "DEFAULT_SEARCH",
           "DEFAULT_SEARCH_POPULATION", "SEARCH_MAX_PARTICLE_STEPS", "SHORT_SEARCH",
           "SHORT_SEARCH_MAX_PARTICLE_STEPS", "add_arguments",
           "resolve_defaults", "resolve_search", "check_args", "command_line", "parse_joint",
           "bounded", "loss_weights"]

DEFAULT_SHARPNESS = 30.0
# the stations (and the run) end at the main drop's strain times (1 + --post-drop): measured on
# the ~800-particle twin (docs/calibration.md "The defaults"), the drop and the return to the
# post-peak level rank the points; the tail past it is one realization of a crack sequence
DEFAULT_WINDOW = "auto"
DEFAULT_POST_DROP = 0.75
# fits where a search runs: a second search (next seed, twice the population) and its fit, the
# lower loss kept; with --noise-mpa they end early when two fits agree
DEFAULT_MULTI_START = 2
DEFAULT_ITERATIONS = 20
DEFAULT_SCREEN = 4
# the global first stage by default (docs/calibration.md, "Benchmark"): 35 generations of 16,
# float32 runs, then LM on forward differences; measured on the ~800-particle twin
DEFAULT_SEARCH = 35
DEFAULT_SEARCH_POPULATION = 16
# the search is the default up to this size of one forward run (particles x steps, all curves):
# its 561 runs take ~12 min at the ~800-particle twin's 2.2 M on 2 CPU cores, ~30 min here
SEARCH_MAX_PARTICLE_STEPS = 5_000_000
# above it and up to the next size, a short search (generations, population) and one fit: on
# the joint two-rate ~800-particle twin (7.6e6) it fixes the tensile strength within 1 %
# (docs/calibration.md "The ~800-particle twin at two rates"), the scan after it finds m
SHORT_SEARCH = (8, 8)
SHORT_SEARCH_MAX_PARTICLE_STEPS = 20_000_000


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Every option of the `calibrate` subcommand on parser `p`."""
    p.add_argument("case", help="case TOML file (specimen, flaws, known constants)")
    p.add_argument("--curve", required=True,
                   help="measured curve: CSV / WebPlotDigitizer export, axial strain and axial "
                        "stress in MPa, compression positive")
    p.add_argument("--strain-unit", choices=("fraction", "percent"), default="fraction",
                   help="unit of the curve's strain column (default fraction)")
    p.add_argument("--fit", required=True, metavar="NAME,NAME,...",
                   help="case keys to fit, e.g. cohesion_MPa,weibull_m")
    p.add_argument("--start", action="append", default=[], metavar="NAME=VALUE",
                   help="start value of a fitted parameter in its case unit (repeatable)")
    p.add_argument("--bounds", action="append", default=[], metavar="NAME=LO:HI",
                   help="narrower fit bounds of a fitted parameter, case units (repeatable; "
                        "e.g. tensile_strength_MPa=5:20 from a Brazilian test); default: the "
                        "case key's allowed range")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a case key (repeatable)")
    p.add_argument("--iterations", type=int, default=DEFAULT_ITERATIONS,
                   help=f"optimiser iterations ({DEFAULT_ITERATIONS})")
    p.add_argument("--method", choices=("lm", "adam", "lbfgs"), default="lm",
                   help="lm (Levenberg-Marquardt on the curve Jacobian, default), adam (Optax) "
                        "or lbfgs (optax.lbfgs direction, Armijo backtracking)")
    p.add_argument("--screen", type=int, default=DEFAULT_SCREEN, metavar="K",
                   help=f"with --search 0: screen K starts (the given one and K-1 random "
                        f"latent perturbations of --spread) by one forward run each; fit from "
                        f"the best ({DEFAULT_SCREEN}; 1: no screening)")
    p.add_argument("--search", type=int, default=None, metavar="G",
                   help=f"global first stage: G generations of CMA-ES (derivative-free, one "
                        f"forward run per sample, initial spread --spread) from the start; the "
                        f"fit starts from its best point and --screen is not used (default "
                        f"{DEFAULT_SEARCH} where one forward run is at most "
                        f"{SEARCH_MAX_PARTICLE_STEPS:.0e} particle-steps or another --search-* "
                        f"option is given, {SHORT_SEARCH[0]} generations of {SHORT_SEARCH[1]} "
                        f"up to {SHORT_SEARCH_MAX_PARTICLE_STEPS:.0e}, else 0, and 0 with "
                        f"--ensemble; 0: none)")
    p.add_argument("--search-population", type=int, default=None, metavar="N",
                   help=f"CMA-ES samples per generation (default {DEFAULT_SEARCH_POPULATION})")
    p.add_argument("--search-realizations", type=int, default=0, metavar="K",
                   help="with --search: each sample's loss is that of the mean curve over K "
                        "runs at the same K random ~0.1 %% changes of its parameters (K times "
                        "the runs): past a flawed specimen's main drop one run is one "
                        "realization of a crack sequence and cannot rank nearby points, the "
                        "mean can (default 0: one run per sample)")
    p.add_argument("--search-stages", choices=("none", "auto"), default="none",
                   help="with --search: none (default) searches all parameters at once; auto "
                        "runs it in three stages where the fit has the softening threshold, a "
                        "tensile parameter and another (2/7 of the generations with the "
                        "softening threshold held, 2/7 with the tensile parameters held, the "
                        "rest on all at a third of the step; measured no better on the "
                        "~800-particle twin, docs/calibration.md)")
    p.add_argument("--search-dtype", choices=("case", "float32"), default=None,
                   help="precision of the search's forward runs: float32 (default with a "
                        "search; ~1.35x faster on 2 CPU cores; its losses agree with float64 "
                        "to ~1 %% of the loss away from the minimum) or the case's (default "
                        "with --ensemble); the fit and the report always run in the case's "
                        "precision")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="forward runs at once (threads) in the search and the screening "
                        "(default: the CPU cores available on the CPU backend, 1 on a GPU); "
                        "the results do not depend on it")
    p.add_argument("--realization", type=int, default=8, metavar="K",
                   help="with --noise-mpa, a fit that fails the misfit test is re-run at K "
                        "random ~0.1 %% changes of its parameters: where the stations past the "
                        "peak move by more than the noise (one realization of a crack "
                        "sequence), the report says so (default 8; 0: off)")
    p.add_argument("--information", type=int, default=0, metavar="K",
                   help="with --noise-mpa: after the fit, the Cramer-Rao bound of the parameters "
                        "from this curve (its trend from the mean of K realizations at +-0.05 "
                        "latent, the noise plus the realization spread): how well any unbiased "
                        "estimate could determine them; 2 (P + 1) K forward runs (default 0: "
                        "off)")
    p.add_argument("--mode", choices=("forward", "reverse", "fd"), default=None,
                   help="derivatives by forward differences of latent step --fd-step (default; "
                        "the slope on a fit step's scale where crack events make the exact "
                        "derivative huge, P + 1 forward runs), jax.jacfwd (forward; default "
                        "with --ensemble) or checkpointed reverse mode")
    p.add_argument("--fd-step", type=float, default=0.02,
                   help="latent step of --mode fd (0.02 ~ 2 %% of a log-scaled parameter)")
    p.add_argument("--learning-rate", type=float, default=0.05,
                   help="Adam step in latent units (0.05 ~ 5 %% of a log-like parameter)")
    p.add_argument("--schedule", choices=("constant", "cosine"), default="constant",
                   help="Adam's learning rate: constant (default) or cosine decay from "
                        "--learning-rate to 5 %% of it over --iterations "
                        "(optax.cosine_decay_schedule)")
    p.add_argument("--stations", type=int, default=32,
                   help="strain stations compared (32, equally spaced over the common range)")
    p.add_argument("--sharpness", type=float, default=None,
                   help=f"model.sharpness of the fit (default: the case's, or "
                        f"{DEFAULT_SHARPNESS:g} for a hard-switch case; 0 keeps hard switches)")
    p.add_argument("--final-strain", type=float, default=None,
                   help="run to this axial strain (default: the curve's last strain)")
    p.add_argument("--multi-start", type=int, default=None, metavar="K",
                   help=f"up to K fits (default {DEFAULT_MULTI_START} where a search runs, else "
                        "1): from the (screened) start and K-1 random latent "
                        "perturbations of it, or with --search K searches (next seed, twice "
                        "the population each) and a fit from each; with --noise-mpa they end "
                        "when two fits reach the stated noise with chi^2 within 9 (a best fit "
                        "no restart confirms gets a warning)")
    p.add_argument("--spread", type=float, default=0.3,
                   help="latent spread of the random starts and the search's initial "
                        "spread (0.3 ~ 30 %%)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random starts")
    p.add_argument("--resume", action="store_true",
                   help="continue from DIR/fit_state.json (same options)")
    p.add_argument("--window", choices=("full", "auto"), default=DEFAULT_WINDOW,
                   help="stations end, with the run, shortly after the curve's main drop "
                        "(auto, default) or cover the whole curve (full)")
    p.add_argument("--post-drop", type=float, default=None, metavar="F",
                   help=f"with --window auto: the stations end at the main drop's strain (the "
                        f"first after the peak below half of it) times 1 + F (default "
                        f"{DEFAULT_POST_DROP:g})")
    p.add_argument("--joint", action="append", default=[],
                   metavar="'CASE.toml;CURVE.csv[;SECTION.KEY=VALUE...]'",
                   help="another curve sharing the fitted parameters, with its own case file "
                        "and --set overrides (after the common --set; repeatable)")
    p.add_argument("--weight", action="append", default=[], metavar="TERM=VALUE",
                   help="weight of a loss term (repeatable, >= 0): curve (1), peak_stress (1), "
                        "peak_strain (0.5), modulus (0.1), and the post-peak features "
                        "drop_strain, residual, energy (0 each); see docs/calibration.md")
    p.add_argument("--scan", type=int, default=scan.DEFAULT_POINTS, metavar="K",
                   help=f"with --noise-mpa, after a best fit that fails the misfit test: the "
                        f"loss along the worst-determined parameter at 2K + 1 latent points "
                        f"{scan.DEFAULT_STEP:g} apart (~2 %%), the others held, and a fit from "
                        f"the lowest where it is below the fit's; the lower fit kept "
                        f"(calibration/scan.py; default {scan.DEFAULT_POINTS}; 0: off)")
    p.add_argument("--profile", type=int, default=0, metavar="K",
                   help="after the fit, profile the worst-determined parameter: refit the "
                        "others with it pinned at K latent steps each side (1-5: +-2.5, 5, "
                        "10, 20, 40 %%; 2K short fits; 0: none, default)")
    ensemble_cli.add_arguments(p)
    p.add_argument("--no-figures", action="store_true", help="write fit.json only")
    p.add_argument("--out", default=None, help="output folder (default calibrations/<case>)")


def _count(option: str, k: int) -> None:
    """A sample count K: 0 (off) or >= 2 (a spread needs two runs)."""
    if k < 0 or k == 1:
        raise ValueError(f"{option} = {k} is out of range: allowed 0 (off) or >= 2")


def resolve_defaults(args: argparse.Namespace) -> None:
    """Write the defaults that depend on other options into `args` (so that fit.json's command
    line names them): --mode fd (forward with --ensemble); with --ensemble (N runs per
    evaluation) --search 0 and --search-dtype case. --search itself, where not given, waits
    for the run's size (`resolve_search`)."""
    if getattr(args, "ensemble", 0):
        args.search = 0 if args.search is None else args.search
        args.search_dtype = "case" if args.search_dtype is None else args.search_dtype
    if args.mode is None:
        args.mode = "forward" if getattr(args, "ensemble", 0) else "fd"


def resolve_search(args: argparse.Namespace, particle_steps: int) -> None:
    """--search not given: DEFAULT_SEARCH generations where one forward run (all curves) is at
    most SEARCH_MAX_PARTICLE_STEPS particle-steps or another search option was given, the
    SHORT_SEARCH up to SHORT_SEARCH_MAX_PARTICLE_STEPS, else 0, with a line saying so; then
    --search-population DEFAULT_SEARCH_POPULATION (the short search's), --multi-start
    DEFAULT_MULTI_START (1 with the short search) and --search-dtype float32 with a search (1
    and case without). In `args`, in place."""
    short = False
    if args.search is None:
        asked = (args.search_population is not None or args.search_dtype is not None
                 or args.search_realizations)
        args.search = DEFAULT_SEARCH if asked or particle_steps <= SEARCH_MAX_PARTICLE_STEPS else 0
        if not args.search and particle_steps <= SHORT_SEARCH_MAX_PARTICLE_STEPS:
            args.search, short = SHORT_SEARCH[0], True
            print(f"a short search: one forward run is {particle_steps:.3g} particle-steps, "
                  f"over the {SEARCH_MAX_PARTICLE_STEPS:.3g} up to which the full one is the "
                  f"default; {SHORT_SEARCH[0]} generations of {SHORT_SEARCH[1]} and one fit "
                  f"(--search {DEFAULT_SEARCH} runs the full one)")
        elif not args.search:
            print(f"no search: one forward run is {particle_steps:.3g} particle-steps, over the "
                  f"{SHORT_SEARCH_MAX_PARTICLE_STEPS:.3g} up to which a search is the default "
                  f"(the full one's {DEFAULT_SEARCH * DEFAULT_SEARCH_POPULATION + 1} runs would "
                  f"take hours on a "
                  f"CPU); fitting from {args.screen} screened starts (--search "
                  f"{DEFAULT_SEARCH} runs it)")
    if args.search_population is None and args.search:
        args.search_population = SHORT_SEARCH[1] if short else DEFAULT_SEARCH_POPULATION
    if args.multi_start is None:
        args.multi_start = DEFAULT_MULTI_START if args.search and not short else 1
    if args.search_dtype is None:
        args.search_dtype = "float32" if args.search else "case"


def check_args(args: argparse.Namespace) -> None:
    """One-line ValueError naming the first option out of its allowed range (after
    `resolve_defaults`, which it calls)."""
    resolve_defaults(args)
    if args.iterations < 0:
        raise ValueError(f"--iterations = {args.iterations} is out of range: allowed >= 0")
    if args.stations < 4:
        raise ValueError(f"--stations = {args.stations} is out of range: allowed >= 4")
    if not 0 <= args.scan <= 200:
        raise ValueError(f"--scan = {args.scan} is out of range: allowed 0 (off) to 200")
    if not 0 <= args.profile <= 5:
        raise ValueError(f"--profile = {args.profile} is out of range: allowed 0 (none) to 5")
    if args.mode == "fd" and args.ensemble:
        raise ValueError("--mode fd with --ensemble: not available (allowed: forward, reverse)")
    if not 0 < args.fd_step <= 1:
        raise ValueError(f"--fd-step = {args.fd_step} is out of range: allowed (0, 1]")
    if args.screen < 1:
        raise ValueError(f"--screen = {args.screen} is out of range: allowed >= 1")
    if args.search is not None and args.search < 0:
        raise ValueError(f"--search = {args.search} is out of range: allowed >= 0")
    if args.search_population is not None and args.search_population < 2:
        raise ValueError(f"--search-population = {args.search_population} is out of range: "
                         "allowed >= 2")
    if args.search_dtype == "float32" and args.search == 0:
        raise ValueError(f"--search-dtype {args.search_dtype} without --search: allowed only "
                         "with --search G > 0")
    _count("--search-realizations", args.search_realizations)
    if args.search_realizations and args.search == 0:
        raise ValueError(f"--search-realizations {args.search_realizations} without --search: "
                         "allowed only with --search G > 0")
    if args.search_realizations and args.ensemble:
        raise ValueError(f"--search-realizations {args.search_realizations} with --ensemble: "
                         "not available (allowed: 0; the ensemble mean already averages)")
    if args.search_dtype != "case" and args.ensemble:
        raise ValueError(f"--search-dtype {args.search_dtype} with --ensemble: not available "
                         "(allowed: case)")
    _count("--realization", args.realization)
    _count("--information", args.information)
    if args.information and (args.noise_mpa is None or args.ensemble):
        raise ValueError(f"--information {args.information} "
                         + ("with --ensemble: not available (allowed: 0)" if args.ensemble else
                            "without --noise-mpa: allowed with the measured curve's noise "
                            "stated (--noise-mpa SIGMA)"))
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers = {args.workers} is out of range: allowed >= 1")
    if not args.spread > 0:
        raise ValueError(f"--spread = {args.spread} is out of range: allowed > 0")
    if args.multi_start is not None and args.multi_start < 1:
        raise ValueError(f"--multi-start = {args.multi_start} is out of range: allowed >= 1")
    if args.schedule != "constant" and args.method != "adam":
        raise ValueError(f"--schedule {args.schedule} with --method {args.method}: allowed only "
                         "with --method adam")
    if not args.learning_rate > 0:
        raise ValueError(f"--learning-rate = {args.learning_rate} is out of range: allowed > 0")
    if args.sharpness is not None and args.sharpness < 0:
        raise ValueError(f"--sharpness = {args.sharpness} is out of range: allowed >= 0")
    if args.post_drop is not None and not 0 <= args.post_drop <= 10:
        raise ValueError(f"--post-drop = {args.post_drop} is out of range: allowed [0, 10]")
    if args.post_drop is not None and args.window != "auto":
        raise ValueError(f"--post-drop {args.post_drop} with --window {args.window}: allowed "
                         "only with --window auto")
    if args.final_strain is not None and not 0 < args.final_strain <= 0.2:
        raise ValueError(f"--final-strain = {args.final_strain} is out of range: allowed "
                         "(0, 0.2]")


def command_line(args: argparse.Namespace) -> list[str]:
    """The calibration as an explicit `rocksph calibrate` command line (every option given)."""
    cmd = ["rocksph", "calibrate", str(args.case)]
    for key, val in vars(args).items():
        opt = "--" + key.replace("_", "-")
        if key in ("case", "func", "command") or val is None or val is False:
            continue
        if val is True:
            cmd.append(opt)
        elif isinstance(val, list):
            cmd += [a for v in val for a in (opt, str(v))]
        else:
            cmd += [opt, str(val)]
    return cmd


def parse_joint(text: str) -> tuple[str, str, list[str]]:
    """'CASE.toml;CURVE.csv[;SECTION.KEY=VALUE...]' -> (case, curve, sets)."""
    items = [s.strip() for s in text.split(";")]
    if len(items) < 2 or not items[0] or not items[1]:
        raise ValueError(f"--joint {text!r}: expected 'CASE.toml;CURVE.csv[;SECTION.KEY=VALUE"
                         "...]'")
    return items[0], items[1], [s for s in items[2:] if s]


def bounded(specs, items: list[str]):
    """The specs with `--bounds NAME=LO:HI` applied (case units; inside the allowed range)."""
    out = {s.name: s for s in specs}
    for item in items:
        name, _, text = item.partition("=")
        name = name.strip()
        lo_text, sep, hi_text = text.partition(":")
        try:
            lo, hi = float(lo_text), float(hi_text)
        except ValueError:
            lo = hi = math.nan
        if name not in out:
            raise ValueError(f"--bounds {item!r}: {name!r} is not among the fitted parameters "
                             f"{list(out)}")
        s = out[name]
        if not (sep and s.kind == "sigmoid" and s.lo <= lo < hi <= s.hi):
            raise ValueError(f"--bounds {item!r}: expected {name}=LO:HI with {s.lo:g} <= LO < "
                             f"HI <= {s.hi:g} {s.unit}")
        out[name] = s.with_bounds(lo, hi)
    return tuple(out.values())


def loss_weights(items: list[str]):
    """`--weight TERM=VALUE` items -> `losses.LossWeights` (one line naming a bad item)."""
    from calibration import losses

    terms = [f for f in losses.LossWeights.__dataclass_fields__ if f != "tau"]
    values: dict[str, float] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or name not in terms:
            raise ValueError(f"--weight {item!r}: expected TERM=VALUE with TERM one of {terms}")
        try:
            values[name] = float(text)
        except ValueError:
            raise ValueError(f"--weight {item!r}: the value is not a number (allowed "
                             ">= 0)") from None
    return losses.LossWeights(**values)
