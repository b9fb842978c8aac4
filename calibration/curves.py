"""Strain stations and resampling: where the simulated and the measured curve are compared.

A *station* is a fixed axial strain (fraction, compression positive) inside the scan. The platen
displacement is a known function of time and dt is fixed, so which record interval a station
falls in is known on the host before the run (`Stations.index`); inside the scan the sampled
stress is the linear interpolation of the record stresses (top platen reaction / width, Pa) at
the station strain (platen displacement / height). The interpolation weights are computed from
the traced record strains, so the sampled stress is differentiable w.r.t. every Params entry.

The record curve is extended by the origin (strain 0, stress 0): the specimen starts at rest and
unloaded, so stations below the first record strain interpolate towards zero.

Units: strain fraction, stress Pa inside (`*_pa`); MPa only at the user boundary.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from rocksph_jax.io import read_experimental_curve
from rocksph_jax.sph.integrate import Record
from rocksph_jax.sph.state import Model, Params

__all__ = ["Stations", "record_strains", "make_stations", "station_grid", "extended_curve",
           "sample", "resample", "load_curve", "common_range"]


@dataclasses.dataclass(frozen=True, eq=False)
class Stations:
    """Station strains (S,) and, per station, the index r into the origin-extended record curve
    with e[r] <= strain <= e[r + 1] (host numpy). `n_records` is the run's record count."""

    strain: np.ndarray
    index: np.ndarray
    n_records: int

    @property
    def n(self) -> int:
        return int(self.strain.shape[0])


def record_strains(model: Model, params: Params, n_steps: int) -> np.ndarray:
    """Axial strain (fraction) at the end of each record interval of a run (host, float64)."""
    every = model.record_every
    n_rec = n_steps // every
    t = (np.arange(1, n_rec + 1, dtype=np.float64) * every) * float(params.dt_s)
    speed, ramp = float(params.platen_speed_m_s), max(float(params.ramp_time_s), 1e-30)
    x = np.clip(t / ramp, 0.0, 1.0)  # float64 twin of rocksph_jax.sph.loading.platen_displacement
    disp = np.where(t < ramp, speed * ramp * (x**3 - 0.5 * x**4), speed * (t - 0.5 * ramp))
    return disp / model.height_m


def make_stations(strain: Sequence[float] | np.ndarray, rec_strain: np.ndarray) -> Stations:
    """Stations at the given strains (fraction) for a run whose record strains are `rec_strain`.

    Raises ValueError if a station lies outside (0, last record strain] or strains are not
    strictly increasing.
    """
    e = np.asarray(strain, np.float64)
    rec = np.asarray(rec_strain, np.float64)
    if e.ndim != 1 or e.size < 2:
        raise ValueError(f"stations: need a 1D array of at least 2 strains, got shape {e.shape}")
    if np.any(np.diff(e) <= 0):
        raise ValueError("stations: strains must be strictly increasing")
    if np.any(np.diff(rec) <= 0):
        raise ValueError("stations: the run's record strains must increase (platen speed > 0)")
    if e[0] <= 0 or e[-1] > rec[-1] * (1 + 1e-12):
        raise ValueError(f"stations: strains [{e[0]:.6g}, {e[-1]:.6g}] are out of range: "
                         f"allowed (0, {rec[-1]:.6g}] (the scan's last record strain)")
    ext = np.concatenate([[0.0], rec])
    idx = np.clip(np.searchsorted(ext, e, side="left") - 1, 0, len(ext) - 2)
    return Stations(strain=e, index=idx.astype(np.int32), n_records=len(rec))


def station_grid(lo: float, hi: float, n: int) -> np.ndarray:
    """n equally spaced strains on [lo, hi] (fraction), lo > 0."""
    if n < 2:
        raise ValueError(f"stations: n = {n} is out of range: allowed >= 2")
    if not 0 < lo < hi:
        raise ValueError(f"stations: range [{lo}, {hi}] is out of range: allowed 0 < lo < hi")
    return np.linspace(lo, hi, n)


def common_range(meas_strain: np.ndarray, rec_strain: np.ndarray,
                 start_fraction: float = 0.02) -> tuple[float, float]:
    """Strain interval that both curves cover: (start_fraction * hi, hi) with hi the smaller of
    the measured and the simulated maximum strain."""
    hi = float(min(np.max(meas_strain), rec_strain[-1]))
    if hi <= 0:
        raise ValueError("stations: the measured and simulated curves share no strain > 0")
    return start_fraction * hi, hi


def extended_curve(model: Model, rec: Record) -> tuple[jax.Array, jax.Array]:
    """(strain, stress Pa) of the records, both with the origin (0, 0) prepended; traceable."""
    e = rec.top_disp_m / model.height_m
    s = rec.top_force_n_m / model.width_m
    zero = jnp.zeros((1,), e.dtype)
    return jnp.concatenate([zero, e]), jnp.concatenate([zero, s])


def sample(strain_ext: jax.Array, stress_ext: jax.Array, stations: Stations | jax.Array,
           station_strain: jax.Array | None = None) -> jax.Array:
    """Stress (Pa) at the stations: linear interpolation in the origin-extended record curve.

    `stations` is a `Stations` or the index array (S,) with `station_strain` (S,) given.
    """
    if isinstance(stations, Stations):
        idx, st = jnp.asarray(stations.index), jnp.asarray(stations.strain, strain_ext.dtype)
    else:
        idx, st = stations, station_strain
    e0, e1 = strain_ext[idx], strain_ext[idx + 1]
    s0, s1 = stress_ext[idx], stress_ext[idx + 1]
    w = (st - e0) / jnp.where(e1 > e0, e1 - e0, 1.0)
    return s0 + w * (s1 - s0)


def resample(strain: np.ndarray, stress: np.ndarray, at: np.ndarray) -> np.ndarray:
    """A measured curve (strain fraction, any stress unit) linearly interpolated at `at`.

    Repeated strains (digitised points on a vertical drop) are averaged first. Raises
    ValueError if `at` leaves the measured strain range.
    """
    e = np.asarray(strain, np.float64)
    s = np.asarray(stress, np.float64)
    at = np.asarray(at, np.float64)
    if e.shape != s.shape or e.ndim != 1 or e.size < 2:
        raise ValueError("resample: strain and stress must be 1D arrays of the same length >= 2")
    if np.any(np.diff(e) < 0):
        raise ValueError("resample: measured strain must be non-decreasing")
    ue, inv = np.unique(e, return_inverse=True)
    us = np.bincount(inv, weights=s) / np.bincount(inv)
    lo = 0.0 if ue[0] > 0 else ue[0]
    if at.min() < lo - 1e-15 or at.max() > ue[-1] * (1 + 1e-9):
        raise ValueError(f"resample: strains [{at.min():.6g}, {at.max():.6g}] are out of range: "
                         f"allowed [{lo:.6g}, {ue[-1]:.6g}] (the measured curve)")
    if ue[0] > 0:  # a digitised curve that does not start at the origin: the origin is known
        ue, us = np.concatenate([[0.0], ue]), np.concatenate([[0.0], us])
    return np.interp(at, ue, us)


def load_curve(path: str | os.PathLike, strain_unit: str = "fraction"
               ) -> tuple[np.ndarray, np.ndarray]:
    """A measured curve from CSV / WebPlotDigitizer export: (strain fraction, stress Pa).

    Sign conventions and units are those of `rocksph_jax.io.read_experimental_curve`
    (compression positive, stress in MPa in the file, strain 'fraction' or 'percent').
    """
    e, s_mpa = read_experimental_curve(path, strain_unit)  # type: ignore[arg-type]
    return e, s_mpa * 1e6
