"""The folder rules of the package (docs/architecture.md), read from the source with `ast`.

* `rocksph_jax/sph/` (the solver, pure JAX) imports nothing else of the project;
* `rocksph_jax/io/` (file formats) imports nothing else of the project;
* inside `rocksph_jax/` only `cli.py` imports `calibration` (the one place that joins them);
* no `__import__` anywhere (it hides edges of the import graph);
* no module over 500 lines in `rocksph_jax/` or `calibration/`.
Every import counts, also those inside functions.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("rocksph_jax", "calibration")
MAX_LINES = 500


def _modules(*folders: str) -> list[Path]:
    return sorted(p for f in folders for p in (ROOT / f).rglob("*.py"))


def _imports(path: Path) -> set[str]:
    """Dotted names of every module `path` imports. `from a import b` counts as `a`, or as
    `a.b` when `a` is a package of the project's tree (`from rocksph_jax import io` imports
    `rocksph_jax.io`, `from rocksph_jax.sph.state import Model` imports `rocksph_jax.sph.state`)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}:{node.lineno}: relative import"
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                is_module = (ROOT / Path(*sub.split("."))).with_suffix(".py").is_file() or (
                    ROOT / Path(*sub.split("."))).is_dir()
                out.add(sub if is_module else node.module)
    return out


def _outside(path: Path, prefix: str) -> set[str]:
    """The project modules `path` imports that lie outside the folder `prefix`."""
    return {n for n in _imports(path) if n.split(".")[0] in PACKAGES
            and not (n == prefix or n.startswith(prefix + "."))}


@pytest.mark.parametrize("folder", ["sph", "io"])
def test_wing_imports_nothing_else_of_the_project(folder):
    prefix = f"rocksph_jax.{folder}"
    offenders = {str(p.relative_to(ROOT)): sorted(_outside(p, prefix))
                 for p in _modules(f"rocksph_jax/{folder}")}
    offenders = {k: v for k, v in offenders.items() if v}
    assert not offenders, f"{prefix} must import only itself: {offenders}"


LAYERS = {  # folder -> the folders of rocksph_jax it may import besides itself
    "case": ("sph", "io"),
    "report": ("io",),
    "run": ("sph", "case", "io", "report"),
}


@pytest.mark.parametrize("folder", sorted(LAYERS))
def test_layers_import_only_the_layers_below(folder):
    allowed = [f"rocksph_jax.{w}" for w in (folder, *LAYERS[folder])]
    offenders = {}
    for p in _modules(f"rocksph_jax/{folder}"):
        bad = {n for n in _outside(p, f"rocksph_jax.{folder}")
               if not any(n == a or n.startswith(a + ".") for a in allowed)
               and n != "rocksph_jax"}  # `from rocksph_jax import __version__`
        if bad:
            offenders[str(p.relative_to(ROOT))] = sorted(bad)
    assert not offenders, f"rocksph_jax.{folder} may import only {allowed}: {offenders}"


def test_only_the_cli_joins_rocksph_jax_and_calibration():
    cli = ROOT / "rocksph_jax" / "cli.py"
    offenders = {str(p.relative_to(ROOT)) for p in _modules("rocksph_jax")
                 if p != cli and any(n.split(".")[0] == "calibration" for n in _imports(p))}
    assert not offenders, f"only rocksph_jax/cli.py may import calibration: {offenders}"


def test_no_dunder_import():
    hits = []
    for p in _modules("rocksph_jax", "calibration", "benchmarks", "tests"):
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                    and node.func.id == "__import__":
                hits.append(f"{p.relative_to(ROOT)}:{node.lineno}")
    assert not hits, f"__import__ hides an import: {hits}"


def test_no_module_over_the_line_limit():
    long = {str(p.relative_to(ROOT)): n for p in _modules(*PACKAGES)
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines: {long}"


def test_the_checks_see_a_violation(tmp_path):
    """The import reader is not blind: a module importing across a wing is caught."""
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from rocksph_jax.run import chunks\n    import calibration.fit\n"
                   "from rocksph_jax import io\n")
    assert _outside(bad, "rocksph_jax.sph") == {"rocksph_jax.run.chunks", "calibration.fit",
                                                "rocksph_jax.io"}
    good = tmp_path / "good.py"
    good.write_text("from rocksph_jax.sph.state import Model\nfrom rocksph_jax.sph import smooth\n")
    assert _outside(good, "rocksph_jax.sph") == set()
