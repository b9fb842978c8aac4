"""Specimens and flaws -> particles on a square lattice (host side, numpy, SI units).

Coordinates: x to the right, y up, origin at the specimen's bottom-left corner; the load is
vertical (platens at y = 0 and y = height). A particle of lattice index (i, j) sits at
((i + 1/2) dx, (j + 1/2) dx).

Flaw shape: a *stadium* (a rectangle with semicircular ends), i.e. all points within
`width / 2` of a straight core segment. `length` is the total tip-to-tip length (core segment
length + width), `width` the aperture. It is the slot a saw or water jet cuts, it has no
sharp corners that would depend on the lattice, and both "inside" and the distance between two
flaws are exact. `angle` is measured from the horizontal (0 = perpendicular to the vertical load),
counter-clockwise positive: 45 deg rises to the right. Particles whose centre lies inside a flaw
(distance to the core segment <= width / 2, ties within 1e-6 dx count as inside) are removed.

The paper's geometries (Tan et al. 2024, section 5 and 6) are `single_flaw` and `double_flaw`.
The double-flaw arrangements (a), (b), (c) of its section 5.2 (after Li 2015) are *not* given in
the paper's text; the three defined in `DOUBLE_FLAW_LAYOUTS` are an assumption of this project.
Constructors in mm / degrees are `Flaw.from_mm`, `Specimen.from_mm` and the scene functions.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

__all__ = [
    "Flaw",
    "Specimen",
    "Particles",
    "make_particles",
    "intact",
    "single_flaw",
    "double_flaw",
    "DOUBLE_FLAW_LAYOUTS",
]

MM = 1e-3  # metres per millimetre
_TOL = 1e-9  # m, geometric tolerance of the containment and ligament checks


def _fail(field: str, value: object, allowed: str) -> ValueError:
    return ValueError(f"{field} = {value!r} is out of range: allowed {allowed}")


def _mm(x_m: float) -> float:
    """Metres to millimetres, rounded for messages."""
    return round(x_m / MM, 6)


@dataclasses.dataclass(frozen=True)
class Flaw:
    """A stadium-shaped slot: tip-to-tip `length_m`, aperture `width_m` (m), `angle_rad` from the
    horizontal (counter-clockwise positive), `centre_m` = (x, y) from the bottom-left corner (m).
    """

    length_m: float
    width_m: float
    angle_rad: float
    centre_m: tuple[float, float]

    def __post_init__(self) -> None:
        for name in ("length_m", "width_m", "angle_rad"):
            object.__setattr__(self, name, float(getattr(self, name)))
        centre = tuple(float(c) for c in self.centre_m)
        object.__setattr__(self, "centre_m", centre)
        if not (math.isfinite(self.length_m) and self.length_m > 0):
            raise _fail("flaw.length_mm", _mm(self.length_m), "> 0")
        if not (math.isfinite(self.width_m) and 0 < self.width_m <= self.length_m):
            raise _fail("flaw.width_mm", _mm(self.width_m),
                        f"(0, length_mm = {_mm(self.length_m)}]")
        if not math.isfinite(self.angle_rad):
            raise _fail("flaw.angle_deg", self.angle_rad, "a finite angle")
        if len(centre) != 2 or not all(math.isfinite(c) for c in centre):
            raise _fail("flaw.centre_mm", self.centre_m, "[x, y], two finite numbers")

    @classmethod
    def from_mm(
        cls, length_mm: float, width_mm: float, angle_deg: float, centre_mm: Sequence[float]
    ) -> Flaw:
        """Flaw from user units: mm and degrees (centre [x, y] mm from the bottom-left corner)."""
        return cls(length_mm * MM, width_mm * MM, math.radians(angle_deg),
                   tuple(c * MM for c in centre_mm))

    def to_mm(self) -> dict[str, float | list[float]]:
        """The flaw as a `[[flaws]]` entry of a case file (mm, degrees; rounded to 1e-6 mm and
        1e-9 deg, for display and for writing case files)."""
        return {
            "length_mm": _mm(self.length_m),
            "width_mm": _mm(self.width_m),
            "angle_deg": round(math.degrees(self.angle_rad), 9),
            "centre_mm": [_mm(c) for c in self.centre_m],
        }

    @property
    def radius_m(self) -> float:
        """Radius of the semicircular ends = width / 2 (m)."""
        return 0.5 * self.width_m

    @property
    def core_m(self) -> tuple[np.ndarray, np.ndarray]:
        """End points (2,) of the core segment (m); the flaw is all points within radius of it."""
        half = 0.5 * (self.length_m - self.width_m)
        d = np.array([math.cos(self.angle_rad), math.sin(self.angle_rad)])
        c = np.asarray(self.centre_m)
        return c - half * d, c + half * d

    @property
    def bounds_m(self) -> tuple[float, float, float, float]:
        """Axis-aligned bounding box (x_min, x_max, y_min, y_max) of the flaw (m), exact."""
        half = 0.5 * (self.length_m - self.width_m)
        ex = half * abs(math.cos(self.angle_rad)) + self.radius_m
        ey = half * abs(math.sin(self.angle_rad)) + self.radius_m
        cx, cy = self.centre_m
        return cx - ex, cx + ex, cy - ey, cy + ey

    def contains(self, points: np.ndarray, tol_m: float = 0.0) -> np.ndarray:
        """Boolean mask (M,) of the points (M, 2) (m) inside the flaw or on its boundary."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        a, b = self.core_m
        return _point_segment_distance(p, a, b) <= self.radius_m + tol_m

    def gap_m(self, other: Flaw) -> float:
        """Shortest distance between the two flaws' boundaries (m); <= 0 where they overlap."""
        return _segment_distance(*self.core_m, *other.core_m) - self.radius_m - other.radius_m


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points p (M, 2) to the segment a-b (m)."""
    ab = b - a
    denom = float(ab @ ab)
    t = np.zeros(len(p)) if denom == 0.0 else np.clip((p - a) @ ab / denom, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _segment_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> float:
    """Distance between the segments a-b and c-d in 2D (0 where they cross)."""
    d1, d2 = _cross(c, d, a), _cross(c, d, b)
    d3, d4 = _cross(a, b, c), _cross(a, b, d)
    if d1 * d2 < 0 and d3 * d4 < 0:
        return 0.0
    return float(min(
        _point_segment_distance(a[None], c, d)[0],
        _point_segment_distance(b[None], c, d)[0],
        _point_segment_distance(c[None], a, b)[0],
        _point_segment_distance(d[None], a, b)[0],
    ))


@dataclasses.dataclass(frozen=True)
class Specimen:
    """Rectangular plane-strain specimen `width_m` x `height_m` (m), lattice spacing `dx_m` (m),
    with flaws. Validated: dx divides both sides and is <= min(width, height) / 4; every flaw is
    at least dx wide, lies >= 2 dx from every edge and does not overlap another flaw.
    """

    width_m: float
    height_m: float
    dx_m: float
    flaws: tuple[Flaw, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "flaws", tuple(self.flaws))
        for name in ("width", "height", "dx"):
            value = getattr(self, f"{name}_m")
            if not (math.isfinite(value) and value > 0):
                raise _fail(f"specimen.{name}_mm", _mm(value), "> 0")
        w, h, dx = self.width_m, self.height_m, self.dx_m
        if dx > min(w, h) / 4 * (1 + 1e-12):
            raise _fail("specimen.dx_mm", _mm(dx),
                        f"(0, {_mm(min(w, h) / 4)}] = min(width_mm, height_mm) / 4")
        for side, length in (("width_mm", w), ("height_mm", h)):
            n = length / dx
            if abs(n - round(n)) > 1e-6 * n:
                raise _fail("specimen.dx_mm", _mm(dx),
                            f"a divisor of specimen.{side} = {_mm(length)} (whole lattice columns)")
        for i, flaw in enumerate(self.flaws):
            if not isinstance(flaw, Flaw):
                raise ValueError(f"flaws[{i}] = {flaw!r} is not a Flaw")
            self._check_flaw(i, flaw)
        for i, fi in enumerate(self.flaws):
            for j in range(i):
                gap = fi.gap_m(self.flaws[j])
                if gap <= 0:
                    raise ValueError(
                        f"flaws[{i}].centre_mm = {[_mm(c) for c in fi.centre_m]} makes flaws[{i}] "
                        f"overlap flaws[{j}] (gap {_mm(gap)} mm): allowed a gap > 0 between flaws"
                    )

    def _check_flaw(self, i: int, flaw: Flaw) -> None:
        dx = self.dx_m
        if flaw.width_m < dx * (1 - 1e-9):
            raise _fail(f"flaws[{i}].width_mm", _mm(flaw.width_m),
                        f"[dx_mm = {_mm(dx)}, length_mm = {_mm(flaw.length_m)}] (a thinner flaw "
                        "removes no particle row reliably)")
        lig = 2 * dx
        x0, x1, y0, y1 = flaw.bounds_m
        if (x1 - x0) > self.width_m - 2 * lig + _TOL or (y1 - y0) > self.height_m - 2 * lig + _TOL:
            raise _fail(f"flaws[{i}].length_mm", _mm(flaw.length_m),
                        f"a flaw that fits inside [{_mm(lig)}, {_mm(self.width_m - lig)}] x "
                        f"[{_mm(lig)}, {_mm(self.height_m - lig)}] mm at angle_deg = "
                        f"{round(math.degrees(flaw.angle_rad), 6)}")
        if x0 < lig - _TOL or y0 < lig - _TOL or x1 > self.width_m - lig + _TOL or (
            y1 > self.height_m - lig + _TOL
        ):
            raise ValueError(
                f"flaws[{i}].centre_mm = {[_mm(c) for c in flaw.centre_m]} is out of range: the "
                f"flaw spans x [{_mm(x0)}, {_mm(x1)}], y [{_mm(y0)}, {_mm(y1)}] mm; allowed: the "
                f"whole flaw inside x [{_mm(lig)}, {_mm(self.width_m - lig)}], y [{_mm(lig)}, "
                f"{_mm(self.height_m - lig)}] mm (a ligament of >= 2 dx to every edge)"
            )

    @classmethod
    def from_mm(
        cls, width_mm: float, height_mm: float, dx_mm: float, flaws: Sequence[Flaw] = ()
    ) -> Specimen:
        """Specimen from sizes in mm (flaws already built, e.g. with `Flaw.from_mm`)."""
        return cls(width_mm * MM, height_mm * MM, dx_mm * MM, tuple(flaws))

    @property
    def shape(self) -> tuple[int, int]:
        """Lattice size (nx, ny) before flaw removal."""
        return round(self.width_m / self.dx_m), round(self.height_m / self.dx_m)


@dataclasses.dataclass(frozen=True, eq=False)
class Particles:
    """Particles of a specimen (read-only numpy arrays, N particles).

    X0: (N, 2) float64 reference positions (m). edge_weight: (N, 2) float64, column 0 = 1 on the
    leftmost lattice column (x < dx), column 1 = 1 on the rightmost (x > width - dx), else 0 (the
    lateral strain is the mean x displacement of the right column minus that of the left over the
    width). lattice_index: (N, 2) int32 lattice index (i, j), X0 = ((i + 1/2) dx, (j + 1/2) dx).
    Ordered row by row from the bottom (j, then i ascending).
    """

    X0: np.ndarray
    edge_weight: np.ndarray
    lattice_index: np.ndarray

    def __post_init__(self) -> None:
        n = self.X0.shape[0]
        for name, dtype in (("X0", np.float64), ("edge_weight", np.float64),
                            ("lattice_index", np.int32)):
            arr = np.array(getattr(self, name), dtype=dtype)
            if arr.shape != (n, 2):
                raise ValueError(f"Particles.{name} has shape {arr.shape}: expected ({n}, 2)")
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    @property
    def n(self) -> int:
        """Number of particles."""
        return int(self.X0.shape[0])


def make_particles(specimen: Specimen) -> Particles:
    """Square lattice of the specimen with the particles inside any flaw removed."""
    nx, ny = specimen.shape
    dx = specimen.dx_m
    j, i = (a.ravel() for a in np.indices((ny, nx)))
    X0 = np.stack([(i + 0.5) * dx, (j + 0.5) * dx], axis=1)
    keep = np.ones(len(X0), dtype=bool)
    for flaw in specimen.flaws:
        keep &= ~flaw.contains(X0, tol_m=1e-6 * dx)
    edge = np.stack([(i == 0), (i == nx - 1)], axis=1).astype(np.float64)
    return Particles(X0=X0[keep], edge_weight=edge[keep],
                     lattice_index=np.stack([i, j], axis=1)[keep])


# ---- the paper's geometries (user units: mm, degrees) -----------------------------------------

# (angle_deg, x offset mm, y offset mm) of each flaw centre from the specimen centre.
# ASSUMED geometries: the paper (section 5.2, after Li 2015) shows them only in a missing figure.
DOUBLE_FLAW_LAYOUTS: dict[str, tuple[tuple[float, float, float], ...]] = {
    # (a) coplanar: both at 45 deg on one 45 deg line through the centre; rock bridge between the
    #     inner tips 2 * 8.5 * sqrt(2) - 14 = 10.04 mm for 14 mm flaws.
    "a": ((45.0, -8.5, -8.5), (45.0, 8.5, 8.5)),
    # (b) parallel, side by side: both at 45 deg, centres 20 mm apart on the horizontal mid-line
    #     (non-coplanar, stepped; bridge angle between the centres 0 deg).
    "b": ((45.0, -10.0, 0.0), (45.0, 10.0, 0.0)),
    # (c) opposed (inverted V): left at 45 deg, right at 135 deg, centres 18 mm apart on the
    #     mid-line; the upper (inner) tips 8.1 mm apart for 14 mm flaws.
    "c": ((45.0, -9.0, 0.0), (135.0, 9.0, 0.0)),
}


def intact(width_mm: float = 50.0, height_mm: float = 100.0, dx_mm: float = 1.0) -> Specimen:
    """Specimen without flaws (mm)."""
    return Specimen.from_mm(width_mm, height_mm, dx_mm)


def single_flaw(
    angle_deg: float = 45.0,
    length_mm: float = 14.0,
    width_mm: float = 2.0,
    *,
    centre_mm: Sequence[float] | None = None,
    specimen_width_mm: float = 50.0,
    specimen_height_mm: float = 100.0,
    dx_mm: float = 1.0,
) -> Specimen:
    """One flaw, at the specimen centre unless `centre_mm` is given (paper sections 5.1, 6.1:
    14 x 2 mm at 0, 30, 45, 60, 75 deg; lengths 10, 14, 20, 26 mm at 45 deg)."""
    centre = (specimen_width_mm / 2, specimen_height_mm / 2) if centre_mm is None else centre_mm
    flaw = Flaw.from_mm(length_mm, width_mm, angle_deg, centre)
    return Specimen.from_mm(specimen_width_mm, specimen_height_mm, dx_mm, (flaw,))


def double_flaw(
    arrangement: str,
    *,
    length_mm: float = 14.0,
    width_mm: float = 2.0,
    specimen_width_mm: float = 50.0,
    specimen_height_mm: float = 100.0,
    dx_mm: float = 1.0,
) -> Specimen:
    """Two flaws in arrangement 'a' (coplanar), 'b' (parallel side by side) or 'c' (opposed,
    inverted V); see `DOUBLE_FLAW_LAYOUTS`. The geometry is ASSUMED: the paper (section 5.2,
    after Li 2015) does not give it in its text."""
    if arrangement not in DOUBLE_FLAW_LAYOUTS:
        allowed = "one of " + ", ".join(map(repr, DOUBLE_FLAW_LAYOUTS))
        raise _fail("arrangement", arrangement, allowed)
    cx, cy = specimen_width_mm / 2, specimen_height_mm / 2
    flaws = tuple(
        Flaw.from_mm(length_mm, width_mm, angle, (cx + ox, cy + oy))
        for angle, ox, oy in DOUBLE_FLAW_LAYOUTS[arrangement]
    )
    return Specimen.from_mm(specimen_width_mm, specimen_height_mm, dx_mm, flaws)
