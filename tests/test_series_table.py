"""benchmarks/series.py: the rows it builds from per-run results (no solver runs)."""

from __future__ import annotations

import pytest

from tests._benchmarks import load

S = load("series")


def _member(series, name, form, seed, peak, label="wing", coalesced=False):
    return {"series": series, "name": name, "form": form, "seed": seed, "dx_mm": 2.0,
            "dt_s": 4.7e-7, "n_particles": 1240, "peak_MPa": peak, "crack_init_MPa": peak / 2,
            "strain_at_peak": 0.003, "tensile_fraction": 0.1, "shear_fraction": 0.05,
            "n_clusters": 2, "wall_s": 1.0, "past_peak": True, "through_going": False,
            "coalesced": coalesced, "tip_crack_angle_deg": [10.0], "tip_crack_elongation": [3.0],
            "tip_crack_tensile_share": [0.8], "tip_tensile_angle_deg": [5.0],
            "tip_shear_angle_deg": [float("nan")],
            "label": label, "final_label": label, "failure_strain": 0.0033}


def test_rows_average_seeds_against_the_same_forms_intact_peak():
    members = [_member("intact", "intact", "none", 0, 30.0, "shear-band"),
               _member("intact", "intact", "weibull", 0, 20.0, "splitting"),
               _member("intact", "intact", "weibull", 1, 30.0, "splitting"),
               _member("angle", "45 deg", "none", 0, 18.0),
               _member("angle", "45 deg", "weibull", 0, 12.0, "wing", True),
               _member("angle", "45 deg", "weibull", 1, 8.0, "mixed", False),
               _member("angle", "45 deg", "weibull", 2, 10.0, "wing", False)]
    rows = {(r["series"], r["name"], r["form"]): r for r in S.aggregate(members)}
    w = rows["angle", "45 deg", "weibull"]
    assert w["n"] == 3 and w["peak_MPa"] == pytest.approx(10.0)
    assert w["peak_std_MPa"] == pytest.approx(2.0)  # ddof 1 of 12, 8, 10
    assert w["peak_over_intact"] == pytest.approx(10.0 / 25.0)
    assert w["init_over_peak"] == pytest.approx(0.5)
    assert w["coalesced"] == pytest.approx(1 / 3) and w["label"] == "wing 2/3"
    assert rows["angle", "45 deg", "none"]["peak_over_intact"] == pytest.approx(0.6)
    # the length series' 14 mm row is the 45 deg run
    assert rows["length", "14 mm", "none"]["peak_MPa"] == 18.0
    assert [k[:2] for k in rows][:3] == [("intact", "intact")] * 2 + [("angle", "45 deg")]


def test_case_list_covers_the_series():
    names = [c[1] for c in S.cases(quick=False)]
    assert names[:8] == ["intact"] + [f"{a} deg" for a in (0, 15, 30, 45, 60, 75, 90)]
    assert {"10 mm", "20 mm", "26 mm", "double a", "double b", "double c"} <= set(names)
    assert [c[1] for c in S.cases(quick=True)] == ["intact", "0 deg", "45 deg", "90 deg",
                                                    "double a"]
