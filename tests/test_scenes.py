"""Specimens, flaws and the particle lattice (numpy only, no simulation)."""

import math
import re

import numpy as np
import pytest

from rocksph_jax.case.scenes import (
    DOUBLE_FLAW_LAYOUTS,
    Flaw,
    Specimen,
    double_flaw,
    intact,
    make_particles,
    single_flaw,
)

MM = 1e-3


def test_intact_lattice_count_positions_and_edges():
    p = make_particles(intact())  # 50 x 100 mm at dx = 1 mm
    assert p.n == 5000
    assert p.X0.dtype == np.float64 and p.X0.shape == (5000, 2)
    np.testing.assert_allclose(p.X0.min(axis=0), [0.5 * MM, 0.5 * MM])
    np.testing.assert_allclose(p.X0.max(axis=0), [49.5 * MM, 99.5 * MM])
    np.testing.assert_allclose(p.X0, (p.lattice_index + 0.5) * MM)
    left, right = p.edge_weight[:, 0] == 1, p.edge_weight[:, 1] == 1
    assert left.sum() == 100 and right.sum() == 100
    assert np.all(p.X0[left, 0] < 1 * MM) and np.all(p.X0[right, 0] > 49 * MM)
    assert set(np.unique(p.edge_weight)) == {0.0, 1.0}
    assert not p.X0.flags.writeable  # frozen


@pytest.mark.parametrize("dx_mm", [1.0, 0.5])
def test_horizontal_flaw_removes_about_its_area(dx_mm):
    p = make_particles(single_flaw(0.0, 14.0, 2.0, dx_mm=dx_mm))
    removed = 50 * 100 / dx_mm**2 - p.n
    area_mm2 = (14.0 - 2.0) * 2.0 + math.pi * 1.0**2  # stadium: rectangle + two half discs
    assert removed == pytest.approx(area_mm2 / dx_mm**2, rel=0.1)


def test_removed_particles_are_exactly_those_inside():
    s = single_flaw(30.0)
    full = make_particles(intact()).X0
    kept = make_particles(s).X0
    inside = s.flaws[0].contains(full)
    assert len(kept) == len(full) - inside.sum()
    assert not s.flaws[0].contains(kept).any()


def test_angle_counter_clockwise_from_horizontal():
    f = Flaw.from_mm(14.0, 2.0, 45.0, (25.0, 50.0))
    r = 6.5  # mm from the centre, inside the 7 mm half length
    c = np.array([25.0, 50.0])
    up_right = c + r * np.array([math.cos(math.pi / 4), math.sin(math.pi / 4)])
    down_right = c + r * np.array([math.cos(math.pi / 4), -math.sin(math.pi / 4)])
    assert f.contains(up_right[None] * MM)[0]  # 45 deg rises to the right
    assert not f.contains(down_right[None] * MM)[0]
    x0, x1, y0, y1 = (b / MM for b in f.bounds_m)
    half = 6.0 * math.cos(math.pi / 4) + 1.0
    assert (x0, x1, y0, y1) == pytest.approx((25 - half, 25 + half, 50 - half, 50 + half))


def test_rotation_by_90_deg_transposes_the_removed_set():
    kw = dict(specimen_width_mm=40.0, specimen_height_mm=40.0, dx_mm=1.0)
    p0 = make_particles(single_flaw(0.0, **kw))
    p90 = make_particles(single_flaw(90.0, **kw))
    keys0 = {tuple(ij) for ij in p0.lattice_index}
    keys90 = {(j, i) for i, j in p90.lattice_index}
    assert keys0 == keys90 and len(keys0) < 1600


def test_flaw_is_symmetric_under_half_turn():
    a = make_particles(single_flaw(30.0)).lattice_index
    b = make_particles(single_flaw(-150.0)).lattice_index
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    "centre, field",
    [
        ((100.0, 50.0), "flaws[0].centre_mm"),  # outside
        ((4.0, 50.0), "flaws[0].centre_mm"),  # crosses the left edge
        ((25.0, 96.0), "flaws[0].centre_mm"),  # crosses the top edge
    ],
)
def test_flaw_outside_or_crossing_edge_is_refused(centre, field):
    with pytest.raises(ValueError, match=re.escape(field)) as err:
        single_flaw(45.0, centre_mm=centre)
    assert "allowed" in str(err.value)


def test_ligament_of_two_dx_is_the_limit():
    # Horizontal 14 x 2 mm flaw: spans x in [cx - 7, cx + 7]. Ligament 2 dx = 2 mm.
    single_flaw(0.0, centre_mm=(9.0, 50.0))  # exactly 2 mm from the left edge: allowed
    with pytest.raises(ValueError, match=re.escape("flaws[0].centre_mm")):
        single_flaw(0.0, centre_mm=(8.9, 50.0))


def test_flaw_longer_than_the_specimen_names_length():
    with pytest.raises(ValueError, match=re.escape("flaws[0].length_mm")):
        single_flaw(0.0, length_mm=48.0)


def test_overlapping_flaws_are_refused():
    a = Flaw.from_mm(14.0, 2.0, 45.0, (25.0, 50.0))
    b = Flaw.from_mm(14.0, 2.0, 135.0, (25.0, 50.0))  # an X: cores cross
    c = Flaw.from_mm(14.0, 2.0, 0.0, (25.0, 50.0))
    d = Flaw.from_mm(14.0, 2.0, 0.0, (25.0, 51.5))  # parallel, cores 1.5 mm apart: overlap
    assert a.gap_m(b) < 0 and c.gap_m(d) == pytest.approx(-0.5 * MM)
    for first, other in ((a, b), (c, d)):
        with pytest.raises(ValueError, match=re.escape("flaws[1].centre_mm")) as err:
            Specimen.from_mm(50.0, 100.0, 1.0, (first, other))
        assert "overlap flaws[0]" in str(err.value)


def test_parallel_flaw_gap_is_exact():
    a = Flaw.from_mm(14.0, 2.0, 0.0, (25.0, 50.0))
    b = Flaw.from_mm(14.0, 2.0, 0.0, (25.0, 55.0))
    assert a.gap_m(b) == pytest.approx(3.0 * MM)  # 5 mm apart minus two 1 mm radii


def test_flaw_narrower_than_dx_is_refused():
    with pytest.raises(ValueError, match=re.escape("flaws[0].width_mm")) as err:
        single_flaw(45.0, width_mm=0.8, dx_mm=1.0)
    assert "dx_mm = 1.0" in str(err.value)
    single_flaw(45.0, width_mm=0.8, dx_mm=0.5)  # fine at a finer lattice


def test_flaw_of_width_dx_removes_a_row_at_any_offset():
    for cy in (50.0, 50.25, 50.5):
        s = single_flaw(0.0, 14.0, 1.0, centre_mm=(25.0, cy))
        assert 5000 - make_particles(s).n >= 13


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(width_mm=-5.0, height_mm=100.0, dx_mm=1.0), "specimen.width_mm"),
        (dict(width_mm=50.0, height_mm=0.0, dx_mm=1.0), "specimen.height_mm"),
        (dict(width_mm=50.0, height_mm=100.0, dx_mm=-1.0), "specimen.dx_mm"),
        (dict(width_mm=50.0, height_mm=100.0, dx_mm=20.0), "specimen.dx_mm"),  # > min / 4
        (dict(width_mm=50.0, height_mm=100.0, dx_mm=1.5), "specimen.dx_mm"),  # does not divide
    ],
)
def test_specimen_validation(kwargs, field):
    with pytest.raises(ValueError, match=re.escape(field)):
        Specimen.from_mm(**kwargs)


def test_flaw_own_validation():
    with pytest.raises(ValueError, match="flaw.length_mm"):
        Flaw.from_mm(-1.0, 2.0, 0.0, (25.0, 50.0))
    with pytest.raises(ValueError, match="flaw.width_mm"):
        Flaw.from_mm(2.0, 3.0, 0.0, (25.0, 50.0))
    with pytest.raises(ValueError, match="flaw.centre_mm"):
        Flaw.from_mm(14.0, 2.0, 0.0, (25.0,))


@pytest.mark.parametrize("arrangement", sorted(DOUBLE_FLAW_LAYOUTS))
def test_double_flaw_arrangements(arrangement):
    s = double_flaw(arrangement)
    assert len(s.flaws) == 2 and s.flaws[0].gap_m(s.flaws[1]) > 0
    removed = 5000 - make_particles(s).n
    assert removed == pytest.approx(2 * 27.14, rel=0.15)


def test_double_flaw_a_is_coplanar_with_a_10_mm_bridge():
    f0, f1 = double_flaw("a").flaws
    a0, b0 = f0.core_m
    a1, b1 = f1.core_m
    bridge = np.linalg.norm(a1 - b0) - f0.radius_m - f1.radius_m  # inner tip to inner tip
    assert bridge / MM == pytest.approx(2 * 8.5 * math.sqrt(2) - 14.0)
    d = (b0 - a0) / np.linalg.norm(b0 - a0)
    off = np.asarray(f1.centre_m) - np.asarray(f0.centre_m)
    assert abs(d[0] * off[1] - d[1] * off[0]) < 1e-12  # centres on the flaws' common line


def test_unknown_double_flaw_arrangement():
    with pytest.raises(ValueError, match="arrangement"):
        double_flaw("d")


def test_flaw_to_mm_round_trip():
    f = Flaw.from_mm(14.0, 2.0, 30.0, (20.0, 40.0))
    assert f.to_mm() == {"length_mm": 14.0, "width_mm": 2.0, "angle_deg": 30.0,
                         "centre_mm": [20.0, 40.0]}
    assert Flaw.from_mm(**f.to_mm()) == f
