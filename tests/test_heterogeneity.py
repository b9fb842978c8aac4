"""Heterogeneous rock (material.heterogeneity = "weibull"): the per-particle flaw draws and
their activation, checked against the Weibull law; seeded runs are reproducible bit for bit,
different seeds give different peaks, and the gradients w.r.t. (log10 k, m) are exact.

The runs use the small 20 x 40 mm specimen at dx 2 mm (198 particles) with an 8 mm flaw at
45 deg, platen 1 m/s, to 0.8 % strain (800 steps), and log10 k = 33: activation strains of
~8e-4 (median), so that tensile flaws decide the peak (at the default 29, ~2.3e-3, shear does).
"""

from __future__ import annotations

import csv
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rocksph_jax import cli, studies
from rocksph_jax.case import config
from rocksph_jax.run import batch, pipeline
from rocksph_jax.sph import integrate
from rocksph_jax.sph.materials import flaws
from rocksph_jax.sph.materials.grady_kipp import crack_speed
from rocksph_jax.sph.materials.mixed import constitutive_update
from rocksph_jax.studies import ensemble

SMALL = ("specimen.width_mm=20", "specimen.height_mm=40", "specimen.dx_mm=2",
         "flaws.0.length_mm=8", "flaws.0.centre_mm=[10.0,20.0]", "loading.platen_speed_m_s=1.0",
         "loading.final_strain=0.008", "numerics.chunk_steps=400",
         'material.heterogeneity="weibull"', "material.weibull_log10_k=33")


def small(*extra: str) -> config.Setup:
    return config.build(config.load_case(None, [*SMALL, *extra]))


# ---- the draws and the activation law (no simulation) -----------------------------------------

@pytest.mark.parametrize(("log10_k", "m"), [(29.0, 9.0), (33.0, 6.0)])
def test_activated_fraction_follows_the_weibull_law(log10_k, m):
    """Fraction of particles with eps_act <= eps = 1 - exp(-k V eps^m) within 4 binomial sigma."""
    s = small(f"material.weibull_log10_k={log10_k}", f"material.weibull_m={m}")
    n = 20000
    eps_act = np.asarray(flaws.activation_strain(jnp.asarray(flaws.flaw_log_draws(n, 3)),
                                                 s.params, s.model))
    k_v = 10.0**log10_k * (2e-3) ** 2 * 1.0  # V = dx^2 x 1 m
    for p in (0.01, 0.1, 0.5, 0.9, 0.99):
        eps = (-math.log1p(-p) / k_v) ** (1.0 / m)  # the strain where the law gives p
        assert flaws.activated_fraction(eps, s.params, s.model) == pytest.approx(p, rel=1e-5)
        observed = np.mean(eps_act <= eps)
        assert abs(observed - p) < 4.0 * math.sqrt(p * (1 - p) / n), (p, observed)


def test_draws_are_reproducible_and_seed_dependent():
    a, b, c = (flaws.flaw_log_draws(500, sd) for sd in (7, 7, 8))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    with pytest.raises(ValueError, match="material.seed"):
        flaws.flaw_log_draws(5, -1)


def test_activation_strain_is_reparameterised_exactly():
    """d eps_act / d log10 k = -ln(10) eps / m and d eps_act / d m = -ln(eps) eps / m (analytic)."""
    s = small()
    draw = jnp.asarray(flaws.flaw_log_draws(50, 0))

    def eps_of(log10_k, m):
        return flaws.activation_strain(draw, s.params.replace(weibull_log10_k=log10_k,
                                                              weibull_m=m), s.model)

    k0, m0 = jnp.float64(33.0), jnp.float64(9.0)
    eps = eps_of(k0, m0)
    dk, dm = jax.jacfwd(eps_of, argnums=(0, 1))(k0, m0)
    np.testing.assert_allclose(dk, -math.log(10.0) * eps / 9.0, rtol=1e-12)
    np.testing.assert_allclose(dm, -jnp.log(eps) * eps / 9.0, rtol=1e-12)


def test_material_point_damage_grows_at_the_crack_speed_over_the_radius():
    """Uniaxial tension of one particle (hard switches): no damage below its activation strain;
    above it D^(1/3) grows by dt c_g / (dx / 2) per step until D = 1."""
    s = small()
    model, p = s.model, s.params
    draw = jnp.asarray(flaws.flaw_log_draws(1, 0))
    eps_act = float(flaws.activation_strain(draw, p, model)[0])
    young = float(p.youngs_modulus_pa)
    dt = 1e-8
    expected_rate = float(crack_speed(p)) / (0.5 * model.dx_m)
    for ratio, n_steps, d_cbrt in ((0.9, 10, 0.0), (1.1, 10, 10 * dt * expected_rate)):
        sigma = jnp.asarray([[ratio * eps_act * young, 0.0, 0.0, 0.0]])  # sigma_1 / E = eps
        dcbrt = jnp.zeros(1)
        for _ in range(n_steps):
            _, _, _, dcbrt, _ = constitutive_update(
                model.replace(plasticity=False), p, sigma, jnp.zeros(1), dcbrt,
                jnp.zeros(1, jnp.int32), jnp.zeros((1, 2, 2)), dt, flaw_log_draw=draw)
        assert float(dcbrt[0]) == pytest.approx(min(d_cbrt, 1.0), rel=1e-6, abs=1e-12)


# ---- seeded runs ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def seeded_runs(tmp_path_factory):
    """stress_strain.csv text of seeds 0, 0, 1 (one compile: the seed is not in the Model)."""
    out = {}
    for tag, seed in (("a", 0), ("b", 0), ("c", 1)):
        d = tmp_path_factory.mktemp(f"seed{tag}")
        pipeline.run_case(small(f"material.seed={seed}"), d, progress=False, snapshots=1,
                          figures=False)
        out[tag] = (d / "stress_strain.csv").read_bytes()
    return out


def _peak_mpa(csv: bytes) -> float:
    lines = [ln for ln in csv.decode().splitlines() if not ln.startswith("#")]
    col = lines[0].split(",").index("axial_stress_MPa")
    return max(float(ln.split(",")[col]) for ln in lines[1:])


def test_same_seed_gives_the_same_csv(seeded_runs):
    assert seeded_runs["a"] == seeded_runs["b"]


def test_two_seeds_give_different_peaks(seeded_runs):
    pa, pc = _peak_mpa(seeded_runs["a"]), _peak_mpa(seeded_runs["c"])
    assert 5.0 < pa < 60.0 and 5.0 < pc < 60.0
    # measured: 19.76 vs 18.14 MPa; well above the 0.01 MPa of the CSV's digits
    assert abs(pa - pc) > 0.2, (pa, pc)


# ---- gradients --------------------------------------------------------------------------------

@pytest.mark.slow
def test_jacfwd_matches_central_differences_on_a_heterogeneous_run():
    """d(top platen stress curve) / d(log10 k, m), float64, smooth switches (sharpness 30), up
    to the peak. Measured (seed 0): central differences converge to jacfwd as the step shrinks,
    max error 0.21 / 1.1e-3 / 5e-5 MPa per unit log10 k at relative steps 1e-4 / 1e-5 / 1e-6
    (derivative ~1.3 MPa); after the peak the cracking cascade is chaotic and differences at any
    step do not converge (as for the continuum form, docs/calibration.md)."""
    s = small('numerics.dtype="float64"', "model.sharpness=30", "loading.final_strain=0.0045")
    st = integrate.initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight,
                                 seed=s.seed)

    def curve(theta):
        p = s.params.replace(weibull_log10_k=theta[0], weibull_m=theta[1])
        _, rec = integrate.simulate(s.model, p, st, s.n_steps)
        return rec.top_force_n_m / s.model.width_m  # force per thickness / width: stress, Pa

    theta = jnp.asarray([33.0, 9.0])
    f = jax.jit(curve)
    y = np.asarray(f(theta))
    J = np.asarray(jax.jit(jax.jacfwd(curve))(theta))
    assert np.all(np.isfinite(J))
    k = int(np.argmax(y))
    peak = float(y[k])
    assert peak > 5e6 and 3 < k < len(y) - 1, "the run must pass its peak"
    pre = slice(0, k + 1)
    for j, h in enumerate((1e-5 * 33.0, 1e-5 * 9.0)):
        e = np.zeros(2)
        e[j] = h
        fd = (np.asarray(f(theta + e)) - np.asarray(f(theta - e))) / (2 * h)
        # the pre-peak curve depends on k and m: the derivative is a few % of the peak per unit
        assert np.max(np.abs(J[pre, j])) > 0.02 * peak
        err = np.max(np.abs(fd[pre] - J[pre, j]))
        assert err < 1e-3 * peak, f"param {j}: max |FD - jacfwd| = {err / 1e6:.3g} MPa/unit"


# ---- seed ensembles ---------------------------------------------------------------------------

def test_seeds_shortcut_makes_a_seed_study_of_a_case_file(tmp_path, capsys):
    case = tmp_path / "rock.toml"
    case.write_text(config.case_to_toml(config.load_case(None, list(SMALL))))
    s = studies.load_study(case, seeds=3)
    assert s.name == "rock_seeds" and s.keys == ["material.seed"]
    assert [p.case["material"]["seed"] for p in s.points] == [0, 1, 2]
    assert len(studies.plan(s)) == 1  # one compile group: the seed is not in the Model
    with pytest.raises(ValueError, match="heterogeneity = 'none'"):
        studies.load_study(case, ['material.heterogeneity="none"'], seeds=2)
    with pytest.raises(ValueError, match="--seeds"):
        studies.load_study(case, seeds=1)
    assert cli.main(["study", str(case), "--seeds", "2", "--list"]) == 0
    listed = capsys.readouterr().out
    assert "2 point(s), 1 compile group(s)" in listed and "material.seed=1" in listed


def test_ensemble_statistics_and_mean_curve():
    e = np.linspace(0.0, 0.01, 11)
    curves = [{"axial_strain": e, "axial_stress_MPa": a * e / 0.01} for a in (10.0, 12.0, 14.0)]
    grid, mean, std = ensemble.mean_curve(curves, np.asarray([0.0, 0.005, 0.01]))
    np.testing.assert_allclose(mean, [0.0, 6.0, 12.0], atol=1e-12)
    np.testing.assert_allclose(std, [0.0, 1.0, 2.0], atol=1e-12)  # ddof 1


def test_seed_study_writes_the_ensemble(seeded_runs, tmp_path):
    """Seeds 0 and 1 as a study: each point is the single run of its seed, and the ensemble
    files hold their statistics."""
    raw = {"study": {"name": "ens", "set": list(SMALL), "batch": "loop", "snapshots": 0},
           "sweep": {"material.seed": [0, 1]}}
    res = studies.run_study(studies.study_from_dict(raw), tmp_path, progress=False)
    peaks = [r["peak_stress_MPa"] for r in res.rows]
    assert peaks[0] == pytest.approx(_peak_mpa(seeded_runs["a"]), abs=0.01)  # CSV digits
    assert peaks[1] == pytest.approx(_peak_mpa(seeded_runs["c"]), abs=0.01)
    names = {p.name for p in res.files}
    assert {"ensemble.csv", "ensemble.md", "ensemble_curves.csv", "ensemble.png"} <= names
    row = next(r for r in csv.DictReader(ln for ln in (tmp_path / "ensemble.csv").open()
                                         if not ln.startswith("#")))
    assert int(row["n_seeds"]) == 2
    assert float(row["peak_stress_MPa_mean"]) == pytest.approx(np.mean(peaks), abs=1e-9)
    assert float(row["peak_stress_MPa_std"]) == pytest.approx(np.std(peaks, ddof=1), abs=1e-9)


def test_vmapped_batch_gives_each_member_its_own_seed():
    """A vmapped batch of seeds 3 and 5 (elastic-damage model: a cheaper compile): each
    member carries the draws of its seed and cracks differently."""
    sets = ["model.plasticity=false", "model.friction=false", "model.xsph=false",
            "model.artificial_stress=false", "loading.final_strain=0.004",
            "material.weibull_log10_k=35", "numerics.chunk_steps=200"]
    setups = [config.build(config.load_case(None, [*SMALL, *sets, f"material.seed={sd}"]))
              for sd in (3, 5)]
    res = batch.run_batch(setups, mode="vmap", snapshots=0)
    for r, sd in zip(res, (3, 5), strict=True):
        assert r.mode == "vmap" and r.error is None
        np.testing.assert_array_equal(np.asarray(r.state.flaw_log_draw),
                                      flaws.flaw_log_draws(r.state.n, sd).astype(np.float32))
    d0, d1 = (np.asarray(r.state.damage) for r in res)
    assert d0.max() > 0.5 and d1.max() > 0.5, "both members must crack"
    assert not np.array_equal(d0 > 0.5, d1 > 0.5)
