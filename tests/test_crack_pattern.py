"""Crack-pattern measure (report.cracks) on hand-made fail fields of a square lattice."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rocksph_jax.report.cracks import Slot, crack_clusters, crack_pattern, slots_from_flaws

DX = 1e-3  # m
W, H = 40e-3, 80e-3  # m


def _slot(cx_mm: float, cy_mm: float, angle_deg: float, length_mm: float = 14.0,
          width_mm: float = 2.0) -> Slot:
    half = 0.5 * (length_mm - width_mm) * 1e-3
    d = np.array([math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))])
    c = np.array([cx_mm, cy_mm]) * 1e-3
    return Slot(c - half * d, c + half * d, 0.5 * width_mm * 1e-3)


def _lattice(slots: list[Slot]) -> np.ndarray:
    j, i = (a.ravel() for a in np.indices((round(H / DX), round(W / DX))))
    x0 = np.stack([(i + 0.5) * DX, (j + 0.5) * DX], axis=1)
    keep = np.ones(len(x0), bool)
    for s in slots:
        keep &= s.distance_m(x0) > 0
    return x0[keep]


def _band(x0: np.ndarray, p0: np.ndarray, p1: np.ndarray, half_width_m: float) -> np.ndarray:
    """Mask of the lattice points within half_width_m of the segment p0-p1 (m)."""
    return Slot(np.asarray(p0), np.asarray(p1), half_width_m).distance_m(x0) <= 0


def test_no_failure_is_none():
    s = _slot(20, 40, 45)
    x0 = _lattice([s])
    m = crack_pattern(x0, np.zeros(len(x0), int), DX, [s], H)
    assert (m["n_tensile"], m["n_shear"], m["n_clusters"], m["label"]) == (0, 0, 0, "none")
    assert not m["through_going"] and not m["coalesced"] and m["flaw_touched"] == [False]
    assert math.isnan(m["tip_crack_angle_deg"][0])


@pytest.mark.parametrize("code, word", [(1, "wing"), (2, "shear")])
def test_vertical_wings_from_the_tips(code, word):
    s = _slot(20, 40, 45)
    x0 = _lattice([s])
    lo, hi = s.tips_m  # lower-left and upper-right tips
    wing = (_band(x0, hi, hi + [0, 15e-3], 0.6 * DX)
            | _band(x0, lo, lo - [0, 15e-3], 0.6 * DX))
    mode = np.where(wing, code, 0)
    m = crack_pattern(x0, mode, DX, [s], H)
    n_mode = (m["n_tensile"], m["n_shear"])[code - 1]
    assert n_mode == int(wing.sum()) and m["n_tensile"] + m["n_shear"] == int(wing.sum())
    assert m["failed_fraction"] == pytest.approx(wing.sum() / len(x0))
    assert m["tip_crack_tensile_share"][0] == (1.0 if code == 1 else 0.0)
    assert m["n_clusters"] == 2 and m["flaw_touched"] == [True]
    assert m["tip_crack_angle_deg"][0] < 8.0  # a vertical band: ~0 deg from the load axis
    assert m["tip_crack_elongation"][0] > 5.0
    assert not m["through_going"] and not m["coalesced"]
    assert m["label"] == word  # a vertical band of shear failures is not a wing crack


def test_mirror_image_bands_from_a_horizontal_flaw_do_not_cancel():
    s = _slot(20, 40, 0)
    x0 = _lattice([s])
    lo, hi = s.tips_m  # left and right tips
    up = 14e-3 * np.array([math.sin(math.radians(35)), math.cos(math.radians(35))])
    bands = (_band(x0, hi, hi + up * [1, 1], 0.6 * DX)  # up and out to the right
             | _band(x0, lo, lo + up * [-1, 1], 0.6 * DX))  # up and out to the left
    m = crack_pattern(x0, np.where(bands, 2, 0), DX, [s], H)
    assert m["tip_crack_angle_deg"][0] == pytest.approx(35.0, abs=6.0)
    assert m["label"] == "shear"


def test_coplanar_shear_crack():
    s = _slot(20, 40, 45)
    x0 = _lattice([s])
    lo, hi = s.tips_m
    u = (hi - lo) / np.linalg.norm(hi - lo)
    band = _band(x0, hi, hi + 12e-3 * u, 0.8 * DX) | _band(x0, lo, lo - 12e-3 * u, 0.8 * DX)
    m = crack_pattern(x0, np.where(band, 2, 0), DX, [s], H)
    assert m["n_shear"] == int(band.sum()) and m["n_tensile"] == 0
    assert m["tip_crack_angle_deg"][0] == pytest.approx(45.0, abs=5.0)
    assert m["label"] == "coplanar"


@pytest.mark.parametrize("gap_mm, coalesced", [(0.0, True), (5.0, False)])
def test_bridge_between_two_slots(gap_mm, coalesced):
    a, b = _slot(11.5, 31.5, 45), _slot(28.5, 48.5, 45)
    x0 = _lattice([a, b])
    p0, p1 = a.tips_m[1], b.tips_m[0]  # the inner tips
    u = (p1 - p0) / np.linalg.norm(p1 - p0)
    mid = 0.5 * (p0 + p1)
    bridge = (_band(x0, p0, mid - 0.5 * gap_mm * 1e-3 * u, 0.8 * DX)
              | _band(x0, mid + 0.5 * gap_mm * 1e-3 * u, p1, 0.8 * DX))
    m = crack_pattern(x0, np.where(bridge, 1, 0), DX, [a, b], H)
    assert m["flaw_touched"] == [True, True]
    assert m["coalesced"] is coalesced
    assert m["n_clusters"] == (1 if coalesced else 2)
    assert (m["label"] == "coalesced") is coalesced


@pytest.mark.parametrize("top_mm, through", [(79.0, True), (60.0, False)])
def test_through_going_split_of_an_intact_specimen(top_mm, through):
    x0 = _lattice([])
    band = _band(x0, np.array([20e-3, 1e-3]), np.array([20e-3, top_mm * 1e-3]), 0.6 * DX)
    m = crack_pattern(x0, np.where(band, 1, 0), DX, [], H)
    assert m["through_going"] is through and m["largest_cluster"] == int(band.sum())
    assert m["label"] == ("splitting" if through else "scattered")


def test_links_reach_diagonal_neighbours_not_two_dx():
    x0 = np.array([[0.5, 0.5], [1.5, 1.5], [3.5, 1.5], [9.5, 9.5]]) * DX
    lab = crack_clusters(x0, np.array([True, True, True, False]), DX)
    assert lab[0] == lab[1] and lab[2] != lab[0] and lab[3] == -1
    assert sorted(lab[:3].tolist()) == [0, 0, 1]  # the larger cluster is 0


def test_slots_from_scene_flaws_match_the_flaw_geometry():
    from rocksph_jax.case.scenes import Flaw

    f = Flaw.from_mm(14.0, 2.0, 30.0, (20.0, 40.0))
    (s,) = slots_from_flaws([f])
    assert s.angle_from_load_deg == pytest.approx(60.0)
    assert np.linalg.norm(s.tips_m[1] - s.tips_m[0]) == pytest.approx(14e-3)
    pts = np.array([[20e-3, 40e-3], [20e-3, 45e-3]])
    assert np.array_equal(s.distance_m(pts) <= 0, f.contains(pts))


def test_wings_and_shear_bands_from_the_same_tips_are_told_apart():
    s = _slot(20, 40, 30)  # 60 deg from the load axis
    x0 = _lattice([s])
    lo, hi = s.tips_m
    wing = (_band(x0, hi, hi + [0, 10e-3], 0.6 * DX)
            | _band(x0, lo, lo - [0, 10e-3], 0.6 * DX))
    out = 13e-3 * np.array([math.sin(math.radians(30)), math.cos(math.radians(30))])
    shear = (_band(x0, hi, hi + out, 1.2 * DX) | _band(x0, lo, lo - out, 1.2 * DX)) & ~wing
    m = crack_pattern(x0, np.where(wing, 1, np.where(shear, 2, 0)), DX, [s], H)
    assert shear.sum() > wing.sum()  # shear dominates the count
    assert m["tip_tensile_angle_deg"][0] < 8.0
    assert m["tip_shear_angle_deg"][0] == pytest.approx(30.0, abs=6.0)
    assert m["label"] == "wing+shear"
