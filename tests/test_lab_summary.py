"""`analysis.lab_summary` against a UCS curve whose report numbers are known in closed form."""

import numpy as np
import pytest

from rocksph_jax.report import metrics as analysis

E_MPA, R = 10e3, 1.0 / 3.0  # plane-strain modulus; lateral ratio nu / (1 - nu) for nu = 0.25
UCS, S_CI, S_CD, RESID = 100.0, 65.0, 85.0, 30.0
B = (1 - R) / (2 * E_MPA * (S_CD - S_CI))  # dilation eps ~ B (s - S_CI)^2 puts the reversal at S_CD


def _curve(n_pre: int = 4001, n_post: int = 2001) -> dict[str, np.ndarray]:
    s_pre = np.linspace(0.0, UCS, n_pre)
    e_pre = s_pre / E_MPA
    lat_pre = -R * s_pre / E_MPA - B * np.maximum(s_pre - S_CI, 0.0) ** 2
    e_pk = e_pre[-1]
    e_post = e_pk + np.linspace(0.0, 0.01, n_post)[1:]
    drop = 0.7 * UCS / 0.004  # linear drop to 0.3 UCS over 0.4 % strain, then flat
    s_post = np.maximum(UCS - drop * (e_post - e_pk), RESID)
    lat_post = lat_pre[-1] - 0.5 * (e_post - e_pk)
    return {"axial_strain": np.r_[e_pre, e_post], "axial_stress_MPa": np.r_[s_pre, s_post],
            "lateral_strain": np.r_[lat_pre, lat_post]}


def test_report_numbers_of_an_analytic_curve():
    c = _curve()
    out = analysis.lab_summary(c, first_failure_strain=S_CI / E_MPA)
    assert set(out) == set(analysis.LAB_KEYS)
    assert out["ucs_MPa"] == pytest.approx(UCS) and out["strain_at_ucs"] == pytest.approx(0.01)
    for k in ("tangent_modulus_50_GPa", "secant_modulus_50_GPa", "average_modulus_GPa"):
        assert out[k] == pytest.approx(E_MPA / 1e3, rel=1e-9), k
    assert out["lateral_ratio_50"] == pytest.approx(R, rel=1e-9)
    assert out["poisson_ratio_50"] == pytest.approx(0.25, rel=1e-9)
    assert out["crack_initiation_MPa"] == pytest.approx(S_CI, rel=1e-9)
    assert out["crack_damage_MPa"] == pytest.approx(S_CD, abs=UCS / 4000)  # station spacing
    assert out["residual_strength_MPa"] == pytest.approx(RESID)
    assert out["post_peak_modulus_GPa"] == pytest.approx(-0.7 * UCS / 0.004 / 1e3, rel=1e-6)
    assert out["crack_initiation_MPa"] < out["crack_damage_MPa"] < out["ucs_MPa"]


def test_absent_events_are_none_not_numbers():
    c = _curve()
    rising = {k: v[:4001] for k, v in c.items()}  # ends at the peak: no post-peak numbers
    rising["lateral_strain"] = -R * rising["axial_strain"]  # no dilation: no reversal
    out = analysis.lab_summary(rising)
    for k in ("crack_initiation_MPa", "crack_damage_MPa", "residual_strength_MPa",
              "post_peak_modulus_GPa"):
        assert out[k] is None, k
    out = analysis.lab_summary(c, first_failure_strain=1.0)  # beyond the curve
    assert out["crack_initiation_MPa"] is None


def test_volumetric_strain_is_plane_strain_sum():
    c = _curve()
    ev = analysis.volumetric_strain(c)
    np.testing.assert_allclose(ev, c["axial_strain"] + c["lateral_strain"], rtol=0, atol=1e-15)


def test_lab_figure_is_written(tmp_path):
    from rocksph_jax.report import figures as plotting

    c = _curve()
    path = plotting.plot_lab(c, tmp_path / "lab.png",
                             analysis.lab_summary(c, first_failure_strain=S_CI / E_MPA))
    assert path.stat().st_size > 10_000
