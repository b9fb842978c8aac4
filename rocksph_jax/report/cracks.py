"""Crack pattern of a final state, for tables compared with a lab's crack sketches (numpy only).

Input: the particles' reference positions X0 (N, 2) m (x right, y up, origin at the
specimen's bottom-left corner, vertical load), their `fail_mode` (N,) (0 intact, 1 tensile,
2 shear: the mode in which the particle failed first, `sph.materials.mixed`), the lattice
spacing dx (m) and the flaws as `Slot`s (the stadium slots of `case.scenes.Flaw`: all points
within `radius_m` of the core segment a-b).

What `crack_pattern` measures (all in the reference configuration):

* counts and fractions (of all particles) of tensile- and shear-failed particles;
* crack clusters: failed particles are linked when their reference distance is <= `link` dx
  (default 1.5: the 8 lattice neighbours); a cluster is a connected set of linked particles;
* a cluster *touches* a flaw when one of its particles lies within `link` dx of the slot's
  boundary, and *touches* an edge band when one lies in the top / bottom 10 % of the height;
* `coalesced`: one cluster touches two flaws; `through_going`: one cluster touches both the top
  and the bottom 10 % band;
* per flaw, the direction of the crack grown from its tips: the failed particles of the clusters
  that touch the flaw, without the flaw's rim (those within `link` dx of the slot) and within one
  flaw length of the nearer tip; per tip, the second-moment tensor of its points about it,
  T = sum (p - tip)(p - tip)^T. The principal axis of T (largest eigenvalue) has an angle from
  the loading (vertical) axis in [0, 90] deg; `tip_crack_angle_deg` is the two tips' angles
  averaged (weighted by their point counts; unsigned, so mirror-image cracks do not cancel):
  ~0 for wing (tensile) cracks parallel to the load, 90 - alpha for a coplanar crack of a flaw
  at alpha from the horizontal (45 deg: 45). `tip_crack_elongation` = sqrt(l_max / l_min) of T
  (1: no direction; large: a straight crack), averaged the same way;
  `tip_crack_tensile_share`: the fraction of those particles that failed in tension;
  `tip_tensile_angle_deg` / `tip_shear_angle_deg`: the same angle for the tensile-failed and
  the shear-failed particles alone (wing cracks and shear bands often leave one tip together;
  nan with fewer than MIN_POINTS = 4 particles of that mode).

`pattern_label` turns these numbers into one word (its rule is in its docstring).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

__all__ = ["Slot", "slots_from_flaws", "crack_clusters", "crack_pattern", "pattern_label",
           "EDGE_BAND", "WING_MAX_DEG", "COPLANAR_TOL_DEG"]

EDGE_BAND = 0.10  # fraction of the height: top / bottom band a through-going crack touches
WING_MAX_DEG = 25.0  # tip cracks this close to the load axis are wing cracks
COPLANAR_TOL_DEG = 15.0  # tip cracks this close to the flaw's own direction are coplanar
MIN_POINTS = 4  # particles of one failure mode needed to give that mode's tip-crack direction


class Slot(NamedTuple):
    """A flaw as a stadium: core segment a_m -> b_m ((2,) m each) and radius_m (m)."""

    a_m: np.ndarray
    b_m: np.ndarray
    radius_m: float

    @property
    def angle_from_load_deg(self) -> float:
        """Angle of the core segment from the vertical (loading) axis, [0, 90] deg."""
        d = np.asarray(self.b_m, float) - np.asarray(self.a_m, float)
        return float(np.degrees(np.arctan2(abs(d[0]), abs(d[1]))))

    @property
    def tips_m(self) -> np.ndarray:
        """(2, 2) tip points (m): the core ends pushed out by the radius along the core."""
        a, b = np.asarray(self.a_m, float), np.asarray(self.b_m, float)
        u = (b - a) / max(float(np.linalg.norm(b - a)), 1e-300)
        return np.stack([a - self.radius_m * u, b + self.radius_m * u])

    def distance_m(self, p: np.ndarray) -> np.ndarray:
        """Distance (M,) of points p (M, 2) (m) to the slot's boundary (<= 0 inside)."""
        a, b = np.asarray(self.a_m, float), np.asarray(self.b_m, float)
        ab = b - a
        den = float(ab @ ab)
        t = np.zeros(len(p)) if den == 0 else np.clip((p - a) @ ab / den, 0.0, 1.0)
        return np.linalg.norm(p - (a + t[:, None] * ab), axis=1) - self.radius_m


def slots_from_flaws(flaws: Sequence[Any]) -> list[Slot]:
    """Slots of `case.scenes.Flaw`-like objects (attributes `core_m`, `radius_m`)."""
    return [Slot(np.asarray(f.core_m[0], float), np.asarray(f.core_m[1], float),
                 float(f.radius_m)) for f in flaws]


def _find(parent: np.ndarray, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = int(parent[i])
    return i


def crack_clusters(X0_m: np.ndarray, failed: np.ndarray, dx_m: float,
                   link: float = 1.5) -> np.ndarray:
    """Cluster label (N,) int of every particle: -1 where not failed, else 0, 1, ... (largest
    cluster first). X0_m (N, 2) m; failed (N,) bool; two failed particles are linked when their
    distance is <= link * dx_m."""
    X0_m = np.asarray(X0_m, float)
    idx = np.nonzero(np.asarray(failed, bool))[0]
    labels = np.full(len(X0_m), -1, int)
    if idx.size == 0:
        return labels
    p = X0_m[idx]
    reach = link * dx_m
    cell = np.floor(p / reach).astype(np.int64)
    buckets: dict[tuple[int, int], list[int]] = {}
    for k, c in enumerate(map(tuple, cell)):
        buckets.setdefault(c, []).append(k)
    parent = np.arange(idx.size)
    for k, (cx, cy) in enumerate(cell):
        for ox in (-1, 0, 1):
            for oy in (-1, 0, 1):
                for j in buckets.get((cx + ox, cy + oy), ()):
                    if j > k and np.sum((p[j] - p[k]) ** 2) <= (reach * (1 + 1e-9)) ** 2:
                        ri, rj = _find(parent, k), _find(parent, j)
                        if ri != rj:
                            parent[max(ri, rj)] = min(ri, rj)
    roots = np.array([_find(parent, k) for k in range(idx.size)])
    uniq, inv, counts = np.unique(roots, return_inverse=True, return_counts=True)
    rank = np.empty(len(uniq), int)
    rank[np.argsort(-counts, kind="stable")] = np.arange(len(uniq))
    labels[idx] = rank[inv]
    return labels


def _tip_direction(p: np.ndarray, slot: Slot) -> tuple[float, float]:
    """(angle from the load axis in deg, elongation) of the points p (M, 2) grown from the
    slot's tips: per tip, the principal axis of the second-moment tensor of its points (those
    nearer to it than to the other tip) about the tip; the two tips' angles (unsigned, so that
    mirror-image cracks do not cancel) and elongations averaged weighted by their point counts.
    (nan, nan) where no tip has 2 points."""
    tips = slot.tips_m
    near = np.argmin(np.linalg.norm(p[:, None, :] - tips[None], axis=2), axis=1)
    angles, elongs, weights = [], [], []
    for t in range(2):
        r = p[near == t] - tips[t]
        if len(r) < 2:
            continue
        w, v = np.linalg.eigh(r.T @ r)
        axis = v[:, 1]
        angles.append(float(np.degrees(np.arctan2(abs(axis[0]), abs(axis[1])))))
        elongs.append(float(np.sqrt(w[1] / w[0])) if w[0] > 0 else float("inf"))
        weights.append(len(r))
    if not weights:
        return float("nan"), float("nan")
    return float(np.average(angles, weights=weights)), float(np.average(elongs,
                                                                          weights=weights))


def crack_pattern(X0_m: np.ndarray, fail_mode: np.ndarray, dx_m: float,
                  slots: Sequence[Slot], height_m: float, link: float = 1.5) -> dict[str, Any]:
    """The crack measures of one final state (see the module docstring).

    X0_m (N, 2) m; fail_mode (N,) int (0 / 1 tensile / 2 shear); dx_m, height_m in m; slots:
    the flaws. Returns a dict: n_particles, n_tensile, n_shear, tensile_fraction,
    shear_fraction, failed_fraction, n_clusters, largest_cluster (particles), through_going,
    coalesced, flaw_touched (list of bool per flaw), tip_crack_angle_deg and
    tip_crack_elongation (lists per flaw, nan where no crack touches the flaw), and `label`
    (`pattern_label`).
    """
    X0_m = np.asarray(X0_m, float)
    mode = np.asarray(fail_mode).astype(int)
    n = len(mode)
    failed = mode > 0
    labels = crack_clusters(X0_m, failed, dx_m, link)
    n_cl = int(labels.max() + 1) if failed.any() else 0
    y = X0_m[:, 1]
    lo, hi = y <= EDGE_BAND * height_m, y >= (1.0 - EDGE_BAND) * height_m
    through = any(np.any(lo & (labels == c)) and np.any(hi & (labels == c)) for c in range(n_cl))
    reach = link * dx_m
    touched_by: list[set[int]] = []
    angles, elongs, tens, wing, shear = [], [], [], [], []
    for s in slots:
        dist = s.distance_m(X0_m)
        cl = set(labels[failed & (dist <= reach)].tolist())
        touched_by.append(cl)
        tips = s.tips_m
        seg = float(np.linalg.norm(tips[1] - tips[0]))
        tip_dist = np.min(np.linalg.norm(X0_m[:, None, :] - tips[None], axis=2), axis=1)
        sel = np.isin(labels, list(cl)) & (dist > reach) & (tip_dist <= seg)
        a, e = _tip_direction(X0_m[sel], s)
        angles.append(a)
        elongs.append(e)
        tens.append(float(np.mean(mode[sel] == 1)) if sel.any() else float("nan"))
        for code, store in ((1, wing), (2, shear)):
            part = sel & (mode == code)
            store.append(_tip_direction(X0_m[part], s)[0] if part.sum() >= MIN_POINTS
                         else float("nan"))
    coalesced = any(touched_by[i] & touched_by[j]
                    for i in range(len(slots)) for j in range(i))
    out: dict[str, Any] = {
        "n_particles": n,
        "n_tensile": int(np.sum(mode == 1)), "n_shear": int(np.sum(mode == 2)),
        "tensile_fraction": float(np.mean(mode == 1)) if n else 0.0,
        "shear_fraction": float(np.mean(mode == 2)) if n else 0.0,
        "failed_fraction": float(np.mean(failed)) if n else 0.0,
        "n_clusters": n_cl,
        "largest_cluster": int(np.sum(labels == 0)),
        "through_going": bool(through), "coalesced": bool(coalesced),
        "flaw_touched": [bool(c) for c in touched_by],
        "tip_crack_angle_deg": angles, "tip_crack_elongation": elongs,
        "tip_crack_tensile_share": tens,
        "tip_tensile_angle_deg": wing, "tip_shear_angle_deg": shear,
    }
    out["label"] = pattern_label(out, [s.angle_from_load_deg for s in slots])
    return out


def pattern_label(m: dict[str, Any], flaw_from_load_deg: Sequence[float]) -> str:
    """One word for a crack pattern `m` (`crack_pattern`'s dict), first rule that holds:

    1. "none": no failed particle.
    2. "coalesced": one cluster touches two flaws.
    3. a crack grew from a flaw's tips (over the touched flaws: tensile share = the mean
       tensile fraction of the tip-crack particles; theta_t, theta_s = the mean directions,
       from the load axis, of their tensile and shear particles; phi = the flaws' own angle
       from the load axis; "wings" = theta_t <= WING_MAX_DEG, 25 deg):
       tensile share >= 0.5: "wing" with wings, "coplanar" if |theta_t - phi| <= 15 deg
       (COPLANAR_TOL_DEG), else "mixed"; tensile share < 0.5: "coplanar" if
       |theta_s - phi| <= 15 deg, "wing+shear" with wings (wing cracks plus inclined shear
       bands from the tips), else "shear".
    4. no crack grew from a flaw: "splitting" if a cluster is through-going and mostly tensile
       (tensile >= shear particles), "shear-band" if through-going and mostly shear, else
       "scattered".
    """
    if m["failed_fraction"] == 0:
        return "none"
    if m["coalesced"]:
        return "coalesced"
    touched = [i for i, t in enumerate(m["flaw_touched"])
               if t and np.isfinite(m["tip_crack_angle_deg"][i])]
    if touched:
        def mean(key: str) -> float:
            v = [m[key][i] for i in touched if np.isfinite(m[key][i])]
            return float(np.mean(v)) if v else float("nan")

        share, phi = mean("tip_crack_tensile_share"), float(
            np.mean([flaw_from_load_deg[i] for i in touched]))
        theta_t, theta_s = mean("tip_tensile_angle_deg"), mean("tip_shear_angle_deg")
        wings = bool(theta_t <= WING_MAX_DEG)
        if share >= 0.5:
            if wings:
                return "wing"
            return "coplanar" if abs(theta_t - phi) <= COPLANAR_TOL_DEG else "mixed"
        if abs(theta_s - phi) <= COPLANAR_TOL_DEG:
            return "coplanar"
        return "wing+shear" if wings else "shear"
    if m["through_going"]:
        return "splitting" if m["n_tensile"] >= m["n_shear"] else "shear-band"
    return "scattered"
