"""The command line's persistent compilation cache: filled by the first run, reused by the
second (no new entries: nothing compiled again), off when asked. The time it saves is measured by
`benchmarks/compile_cache.py`, not asserted here."""

import os
import subprocess
import sys

SMALL = ["--set", "specimen.width_mm=10", "--set", "specimen.height_mm=20",
         "--set", "specimen.dx_mm=2", "--set", "flaws=[]", "--set", "loading.final_strain=0.002",
         "--no-figures", "--quiet", "--snapshots", "0"]


def _run(tmp_path, out: str, **env) -> subprocess.CompletedProcess:
    full = {**os.environ, **env}
    full.pop("JAX_COMPILATION_CACHE_DIR", None)
    return subprocess.run([sys.executable, "-m", "rocksph_jax.cli", "run", *SMALL, "--out",
                           str(tmp_path / out)], env=full, capture_output=True, text=True,
                          timeout=600)


def _entries(d):
    return sorted(p.name for p in d.rglob("*") if p.is_file())


def test_second_run_compiles_nothing(tmp_path):
    cache = tmp_path / "cache"
    env = {"ROCKSPH_COMPILE_CACHE": "on", "ROCKSPH_COMPILE_CACHE_DIR": str(cache)}
    first = _run(tmp_path, "a", **env)
    assert first.returncode == 0, first.stderr
    filled = _entries(cache)
    assert filled, "the first run must write compiled programs to the cache"
    second = _run(tmp_path, "b", **env)
    assert second.returncode == 0, second.stderr
    assert _entries(cache) == filled  # every program came from the cache
    a = (tmp_path / "a" / "stress_strain.csv").read_text()
    assert a == (tmp_path / "b" / "stress_strain.csv").read_text()  # same program, same numbers


def test_cache_off(tmp_path, monkeypatch):
    """Switched off (every spelling): `enable` configures nothing and creates no folder. In
    process: the command line calls `enable` and nothing else of the cache."""
    import jax

    from rocksph_jax import compile_cache

    cache = tmp_path / "cache"
    monkeypatch.setenv("ROCKSPH_COMPILE_CACHE_DIR", str(cache))
    given = jax.config.jax_compilation_cache_dir  # a folder the user gave JAX is left alone
    jax.config.update("jax_compilation_cache_dir", None)
    try:
        for word in ("off", "0", "false", "No"):
            monkeypatch.setenv("ROCKSPH_COMPILE_CACHE", word)
            assert compile_cache.cache_dir() is None
            assert compile_cache.enable() is None
        assert not cache.exists() and not jax.config.jax_compilation_cache_dir
    finally:
        jax.config.update("jax_compilation_cache_dir", given)
    monkeypatch.setenv("ROCKSPH_COMPILE_CACHE", "on")
    assert compile_cache.cache_dir() == cache  # the folder it would use when on
