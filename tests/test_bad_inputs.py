"""The bad-input catalogue: every place a user speaks, through the CLI entry point.

Each case runs `rocksph_jax.cli.main([...])` and must give exit status 2 and exactly ONE line on
stderr that names the field (the TOML key, option, file, line or column) and what is allowed,
and no traceback. No case reaches a simulation: every input is refused before anything runs.
The list of cases is reproduced in docs/robustness.md (test_docs_list_every_case keeps the two
in step).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from rocksph_jax import cli, io
from rocksph_jax.case import config

ROOT = Path(__file__).resolve().parents[1]

# name -> (kind, content, extra argv, substrings the one-line message must contain)
#   kind "case": `rocksph case FILE [extra]` with FILE holding `content` (TOML text or bytes)
#   kind "set": `rocksph case --set content`
#   kind "curve": `rocksph plot RUN.h5 --curve FILE [extra]`, FILE holding `content`
#   kind "argv": `rocksph <content...>` with {run}, {tmp}, {text}, {foreign}, {case} replaced
FLAW = "[[flaws]]\n"
CATALOGUE: dict[str, tuple[str, object, list[str], tuple[str, ...]]] = {
    # ---- TOML case files: keys and types
    "unknown key": ("case", "[material]\ncohesion = 20\n", [],
                    ("material.cohesion", "allowed keys", "cohesion_MPa")),
    "unknown section": ("case", "[materials]\ncohesion_MPa = 20\n", [],
                        ("'materials'", "allowed sections")),
    "string for a number": ("case", "[material]\ncohesion_MPa = '15'\n", [],
                            ("material.cohesion_MPa", "expected a number")),
    "boolean for a number": ("case", "[specimen]\nwidth_mm = true\n", [],
                             ("specimen.width_mm", "expected a number")),
    "float for an integer": ("case", "[numerics]\nrecord_every = 2.5\n", [],
                             ("numerics.record_every", "expected an integer")),
    "number for a boolean": ("case", "[model]\ndamage = 1\n", [],
                             ("model.damage", "true/false")),
    "section not a table": ("case", "material = 3\n", [], ("material", "expected a table")),
    "flaws not an array": ("case", "flaws = 3\n", [], ("flaws", "array of tables")),
    "flaw centre one number": ("case", FLAW + "centre_mm = [25]\n", [],
                               ("flaws[0].centre_mm", "two numbers")),
    "unknown choice dtype": ("case", "[numerics]\ndtype = 'float16'\n", [],
                             ("numerics.dtype", "'float32', 'float64'")),
    "unknown choice tension": ("case", "[model]\ntension = 'bui'\n", [],
                               ("model.tension", "'paper', 'cap'")),
    "name with a slash": ("case", "[meta]\nname = '../x'\n", [], ("meta.name", "allowed")),
    # ---- sizes and geometry
    "negative width": ("case", "[specimen]\nwidth_mm = -50\n", [],
                       ("specimen.width_mm", "allowed (0, inf)")),
    "zero dx": ("case", "[specimen]\ndx_mm = 0\n", [], ("specimen.dx_mm", "allowed (0, inf)")),
    "dx above a quarter side": ("case", "[specimen]\ndx_mm = 30\n", [],
                                ("specimen.dx_mm", "min(width_mm, height_mm) / 4")),
    "dx not a divisor": ("case", "[specimen]\ndx_mm = 0.7\n", [],
                         ("specimen.dx_mm", "divisor of specimen.width_mm")),
    "dx in metres (too many particles)": ("case", "[specimen]\ndx_mm = 0.001\n", [],
                                          ("specimen.dx_mm", "particles", "allowed dx_mm >=")),
    "dx larger than the flaw width": ("case", "[specimen]\ndx_mm = 2.5\n" + FLAW, [],
                                      ("flaws[0].width_mm", "[dx_mm = 2.5")),
    "flaw wider than long": ("case", FLAW + "width_mm = 20\n", [],
                             ("flaws[0].width_mm", "length_mm = 14.0")),
    "flaw too long to fit": ("case", FLAW + "length_mm = 60\nangle_deg = 0\n", [],
                             ("flaws[0].length_mm", "fits inside")),
    "flaw outside the specimen": ("case", FLAW + "centre_mm = [60, 50]\n", [],
                                  ("flaws[0].centre_mm", "allowed", "inside")),
    "flaw crossing the edge": ("case", FLAW + "centre_mm = [3, 50]\n", [],
                               ("flaws[0].centre_mm", "ligament")),
    "overlapping flaws": ("case", FLAW + FLAW + "angle_deg = 135\n", [],
                          ("flaws[1].centre_mm", "overlap flaws[0]", "gap > 0")),
    "flaw angle out of range": ("case", FLAW + "angle_deg = 270\n", [],
                                ("flaws[0].angle_deg", "[-180, 180]")),
    # ---- material
    "negative modulus": ("case", "[material]\nbulk_modulus_GPa = -3.31\n", [],
                         ("material.bulk_modulus_GPa", "(0, 1000]")),
    "zero shear modulus": ("case", "[material]\nshear_modulus_GPa = 0\n", [],
                           ("material.shear_modulus_GPa", "(0, 1000]")),
    "cohesion below residual": (
        "case", "[material]\ncohesion_MPa = 1\nresidual_cohesion_MPa = 1.5\n", [],
        ("material.residual_cohesion_MPa", "[0, cohesion_MPa = 1.0]")),
    "cohesion in Pa": ("case", "[material]\ncohesion_MPa = 15e6\n", [],
                       ("material.cohesion_MPa", "(0, 1000]", "the unit is MPa")),
    "modulus in Pa": ("case", "[material]\nshear_modulus_GPa = 2.5e9\n", [],
                      ("material.shear_modulus_GPa", "(0, 1000]", "the unit is GPa")),
    "density in g/cm3": ("case", "[material]\ndensity_kg_m3 = 2.41\n", [],
                         ("material.density_kg_m3", "[100, 25000]")),
    "NaN value": ("case", "[material]\ncohesion_MPa = nan\n", [],
                  ("material.cohesion_MPa", "(0, 1000]")),
    "infinite value": ("case", "[material]\nweibull_m = inf\n", [],
                       ("material.weibull_m", "(0, 100]")),
    "friction angle 90 deg": ("case", "[material]\nfriction_angle_deg = 90\n", [],
                              ("material.friction_angle_deg", "[0, 90)")),
    "dilatancy above friction": ("case", "[material]\ndilatancy_angle_deg = 50\n", [],
                                 ("material.dilatancy_angle_deg", "friction_angle_deg = 45.0")),
    "zero softening threshold": ("case", "[material]\nsoftening_threshold = 0\n", [],
                                 ("material.softening_threshold", "(0, 1]")),
    "weibull log10 k out of range": ("case", "[material]\nweibull_log10_k = 120\n", [],
                                     ("material.weibull_log10_k", "[0, 100]")),
    # ---- loading and numerics
    "final strain in percent": ("case", "[loading]\nfinal_strain = 1.2\n", [],
                                ("loading.final_strain", "(0, 0.2]")),
    "platen friction 3": ("case", "[loading]\nplaten_friction = 3\n", [],
                          ("loading.platen_friction", "[0, 2]")),
    "zero platen speed": ("case", "[loading]\nplaten_speed_m_s = 0\n", [],
                          ("loading.platen_speed_m_s", "(0, inf)")),
    "platen speed beyond the step CFL": ("case", "[loading]\nplaten_speed_m_s = 1000\n", [],
                                         ("loading.platen_speed_m_s", "dx per time step",
                                          "allowed (0, ")),
    "cfl above 0.5": ("case", "[numerics]\ncfl = 0.6\n", [],
                      ("numerics.cfl", "CFL violation", "(0, 0.5]")),
    "chunk not a multiple of record": ("case", "[numerics]\nchunk_steps = 510\n", [],
                                       ("numerics.chunk_steps", "multiple of numerics.record")),
    "neighbour capacity 2": ("case", "[numerics]\nneighbour_capacity = 2\n", [],
                             ("numerics.neighbour_capacity", "0 or [4, inf)")),
    # ---- the file itself
    "malformed TOML": ("case", "[specimen\nwidth_mm = 50\n", [], ("not valid TOML", "line 1")),
    "binary case file": ("case", b"\x89HDF\r\n\x1a\n\xff\xfe\x00", [], ("not a TOML text file",)),
    "missing case file": ("argv", ["case", "{tmp}/missing.toml"], [],
                          ("missing.toml", "no such file")),
    "directory for a case file": ("argv", ["case", "{tmp}"], [], ("is a directory",)),
    # ---- --set
    "--set without '='": ("set", "material.cohesion_MPa", [], ("expected section.key=value",)),
    "--set without a section": ("set", "cohesion_MPa=20", [], ("expected section.key=value",)),
    "--set empty key": ("set", "material.=20", [], ("expected section.key=value",)),
    "--set unknown section": ("set", "materials.cohesion_MPa=20", [],
                              ("unknown section 'materials'", "allowed")),
    "--set unknown key": ("set", "material.cohesion=20", [],
                          ("material.cohesion", "allowed keys")),
    "--set word for a number": ("set", "material.cohesion_MPa=abc", [],
                                ("material.cohesion_MPa", "expected a number")),
    "--set flaw index out of range": ("set", "flaws.3.angle_deg=30", [],
                                      ("flaw index 3 is out of range", "allowed 0..1")),
    "--set flaw index not a number": ("set", "flaws.x.angle_deg=30", [],
                                      ("flaws.N.key=value",)),
    # ---- measured curve files (rocksph plot RUN --curve)
    "empty curve file": ("curve", "", [], ("no data rows",)),
    "curve not a number": ("curve", "0,0\n0.001,abc\n0.002,3\n", [],
                           ("line 2", "'axial_stress_MPa'", "cannot read 'abc'")),
    "curve non-monotone strain": ("curve", "0,0\n0.002,5\n0.001,6\n", [],
                                  ("non-monotone strain at line 3", "non-decreasing")),
    "curve negative stress": ("curve", "0,0\n0.001,-5\n0.002,-9\n", [],
                              ("line 2", "'axial_stress_MPa'", "negative")),
    "curve NaN": ("curve", "0,0\n0.001,nan\n0.002,3\n", [], ("line 2", "not finite")),
    "curve too few rows": ("curve", "0,0\n0.001,5\n", [], ("at least 3",)),
    "curve three columns": ("curve", "0,0,1\n0.001,5,1\n0.002,6,1\n", [], ("3 columns",)),
    "curve stress in Pa": ("curve", "0,0\n0.001,5e6\n0.002,9e6\n", [],
                           ("'axial_stress_MPa'", "allowed [0, 5000]", "Pa")),
    "curve percent read as fraction": ("curve", "0,0\n0.6,10\n1.2,20\n", [],
                                       ("'axial_strain'", "allowed [0, 1]", "percent")),
    "curve bad strain unit": ("curve", "0,0\n0.001,5\n0.002,6\n", ["--strain-unit", "permille"],
                              ("--strain-unit", "invalid choice")),
    "missing curve file": ("argv", ["plot", "{run}", "--curve", "{tmp}/nope.csv"], [],
                           ("nope.csv", "curve file not found")),
    "directory for a curve file": ("argv", ["plot", "{run}", "--curve", "{tmp}"], [],
                                   ("is a directory",)),
    # ---- run files (--restart, plot)
    "missing run file": ("argv", ["run", "--restart", "{tmp}/none.h5"], [],
                         ("none.h5", "run file not found")),
    "directory for a run file": ("argv", ["run", "--restart", "{tmp}"], [],
                                 ("is a directory",)),
    "text file for a run file": ("argv", ["plot", "{text}"], [], ("not an HDF5 file",)),
    "foreign HDF5 file": ("argv", ["run", "--restart", "{foreign}"], [],
                          ("not a rocksph_jax run file",)),
    "run file without restart state": ("argv", ["run", "--restart", "{run}"], [],
                                       ("no /restart group",)),
    "--restart with a case": ("argv", ["run", "--restart", "{run}", "{case}"], [],
                              ("--restart", "allowed without CASE.toml and --set")),
    # ---- command-line options
    "unknown option": ("argv", ["run", "--bogus"], [], ("unrecognized arguments: --bogus",)),
    "unknown command": ("argv", ["frobnicate"], [], ("invalid choice: 'frobnicate'",)),
    "option of the wrong type": ("argv", ["run", "--snapshots", "x"], [],
                                 ("--snapshots", "invalid int value")),
    "negative snapshots": ("argv", ["run", "{case}", "--snapshots", "-1"], [],
                           ("--snapshots = -1", "allowed [0, inf)")),
    "negative save interval": ("argv", ["run", "{case}", "--save-every", "-1"], [],
                               ("--save-every = -1.0", "allowed [0, inf)")),
    "bad ROCKSPH_SAVE_EVERY_S": ("argv", ["run", "{case}"], ["env:abc"],
                                 ("ROCKSPH_SAVE_EVERY_S = 'abc'", "allowed [0, inf)")),
}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A valid run file (no restart state), a foreign HDF5 file, a text file, a valid case."""
    import h5py

    d = tmp_path_factory.mktemp("bad_inputs")
    case = config.load_case(None, ["flaws=[]", "specimen.width_mm=10", "specimen.height_mm=20",
                                   "specimen.dx_mm=2"])
    n = 5
    curve = {c: np.linspace(0.0, 1.0, n) for c in io.CURVE_COLUMNS}
    meta = {"version": "test", "jax_version": "test", "dtype": "float32", "case": case,
            "params": {"cohesion_pa": 15e6}}
    io.write_run(d / "run.h5", meta, curve)
    with h5py.File(d / "foreign.h5", "w") as f:
        f["x"] = 1
    (d / "notes.txt").write_text("not a run file\n")
    (d / "case.toml").write_text(config.case_to_toml(case))
    return {"run": str(d / "run.h5"), "foreign": str(d / "foreign.h5"),
            "text": str(d / "notes.txt"), "case": str(d / "case.toml")}


def _argv(kind, content, extra, tmp_path, files):
    if kind in ("case", "curve"):
        path = tmp_path / ("in.toml" if kind == "case" else "curve.csv")
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
        if kind == "case":
            return ["case", str(path), *extra]
        return ["plot", files["run"], "--curve", str(path), *extra]
    if kind == "set":
        return ["case", "--set", content, *extra]
    subs = dict(files, tmp=str(tmp_path))
    return [a.format(**subs) for a in content]


@pytest.mark.parametrize("name", list(CATALOGUE))
def test_bad_input_gives_one_clear_line(name, tmp_path, files, capsys, monkeypatch):
    kind, content, extra, expected = CATALOGUE[name]
    env = [e for e in extra if e.startswith("env:")]
    extra = [e for e in extra if not e.startswith("env:")]
    monkeypatch.delenv("ROCKSPH_SAVE_EVERY_S", raising=False)
    for e in env:
        monkeypatch.setenv("ROCKSPH_SAVE_EVERY_S", e[4:])
    argv = _argv(kind, content, extra, tmp_path, files)
    try:
        rc = cli.main(argv)
    except SystemExit as exc:  # argparse
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2, (argv, err)
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert re.match(r"rocksph( \w+)?: error: ", lines[0]), lines[0]
    for s in expected:
        assert s in lines[0], (s, lines[0])


def test_catalogue_is_large_enough():
    assert len(CATALOGUE) >= 30


def test_docs_list_every_case():
    text = (ROOT / "docs" / "robustness.md").read_text()
    missing = [name for name in CATALOGUE if f"| {name} |" not in text]
    assert not missing, f"docs/robustness.md lacks catalogue rows: {missing}"
