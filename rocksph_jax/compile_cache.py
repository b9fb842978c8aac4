"""JAX's persistent compilation cache, on by default for the command line.

A run compiles its chunked step function once per shape; with the cache a repeated run of the
same shapes (same case geometry, capacities, dtype and chunk length) loads the compiled program
instead of compiling it again.

Where: `$ROCKSPH_COMPILE_CACHE_DIR`, else `$XDG_CACHE_HOME/rocksph_jax/xla/<host>`, else
`~/.cache/rocksph_jax/xla/<host>`, with <host> a fingerprint of the CPU model and its
instruction-set flags: a home folder shared by cluster nodes of different CPUs never hands one
node a program compiled for another's instruction set. Off: `--no-compile-cache` or
`ROCKSPH_COMPILE_CACHE=off` (also `0`,
`false`, `no`). A cache directory the user already gave JAX (`JAX_COMPILATION_CACHE_DIR` or
`jax.config`) is left as it is.
"""

from __future__ import annotations

import hashlib
import os
import platform
from pathlib import Path

__all__ = ["cache_dir", "enable", "host_fingerprint", "quiet_xla_logs"]

_OFF = {"0", "off", "false", "no"}


def cache_dir() -> Path | None:
    """The directory the command line uses, or None when the cache is switched off."""
    if os.environ.get("ROCKSPH_COMPILE_CACHE", "on").strip().lower() in _OFF:
        return None
    if os.environ.get("ROCKSPH_COMPILE_CACHE_DIR"):
        return Path(os.environ["ROCKSPH_COMPILE_CACHE_DIR"]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "rocksph_jax" / "xla" / host_fingerprint()


def host_fingerprint() -> str:
    """12 hex digits from the machine type, CPU model and ISA flags (Linux /proc/cpuinfo)."""
    text = platform.machine() + platform.processor()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith(("model name", "flags", "Features")):
                    text += line
                if line.strip() == "":
                    break  # the first processor's block describes them all
    except OSError:
        pass
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def enable(directory: str | Path | None = None) -> Path | None:
    """Turn the persistent cache on in `directory` (default `cache_dir()`); returns the
    directory in use, or None when switched off. Call before the first compile."""
    import jax

    current = jax.config.jax_compilation_cache_dir
    if current:  # the user configured JAX themselves
        return Path(current)
    target = Path(directory) if directory is not None else cache_dir()
    if target is None:
        return None
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # an unwritable cache only costs compile time: run without it
    jax.config.update("jax_compilation_cache_dir", str(target))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return target


def quiet_xla_logs() -> bool:
    """Hide XLA's C++ log lines below FATAL (TF_CPP_MIN_LOG_LEVEL=3) unless the user set the
    level. With the cache on, jaxlib 0.10 logs one ERROR line per loaded program that its
    tuning flags (+prefer-no-gather, +prefer-no-scatter) are "not supported on the host"; they
    are not instruction-set features, and the cache folder is already per host
    (`host_fingerprint`). Only effective before JAX is imported; returns whether it was."""
    import sys

    if "TF_CPP_MIN_LOG_LEVEL" in os.environ:
        return False
    if "jax" in sys.modules or "jaxlib" in sys.modules:
        return False
    os.environ["TF_CPP_MIN_LOG_LEVEL"] = "3"
    return True
