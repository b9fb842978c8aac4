"""Figure layout: every label, title and legend lies inside its figure, the study legend sits
beside the curves (never over a peak), and snapshot titles give the axial strain and stress of
the curve at the snapshot's time (not internal names or time in ms)."""

from __future__ import annotations

import types

import numpy as np
import pytest

from calibration import plots as calibration_plots
from rocksph_jax.report import figures
from rocksph_jax.studies import figures as study_figures
from tests.test_plotting import synthetic_curve, synthetic_snapshot


@pytest.fixture
def captured(monkeypatch):
    """The Figure objects the plotting modules would save (saving still happens)."""
    figs = []
    for module in (figures, calibration_plots, study_figures):
        original = module._save

        def keep(fig, path, *args, _original=original, **kwargs):
            figs.append(fig)
            return _original(fig, path, *args, **kwargs)

        monkeypatch.setattr(module, "_save", keep)
    return figs


def _texts(fig):
    """Every visible text artist (titles, axis labels, tick labels, legend) of a figure."""
    out = [t for t in fig.texts if t.get_text()]
    for ax in fig.axes:
        out += [ax.title, ax.xaxis.label, ax.yaxis.label]
        legend = ax.get_legend()
        if legend is not None:
            out.append(legend)
    return [t for t in out if not hasattr(t, "get_text") or t.get_text()]


def _assert_inside(fig, slack_px: float = 1.0):
    fig.canvas.draw()  # the layout as saved (equal-aspect axes settle when drawn)
    renderer = fig.canvas.get_renderer()
    w, h = fig.bbox.width, fig.bbox.height
    for t in _texts(fig):
        b = t.get_window_extent(renderer)
        name = t.get_text() if hasattr(t, "get_text") else type(t).__name__
        assert b.x0 >= -slack_px and b.y0 >= -slack_px, f"{name!r} cut off at the lower left"
        assert b.x1 <= w + slack_px and b.y1 <= h + slack_px, f"{name!r} cut off at the top right"


def test_calibration_loss_history_labels_fit(captured, tmp_path):
    calibration_plots.plot_loss_history(tmp_path / "loss.png", [0.3, 0.1, 0.02, 0.004, 0.0039])
    _assert_inside(captured[-1])


def test_run_figures_labels_fit(captured, tmp_path):
    curve = synthetic_curve()
    figures.plot_curve(curve, tmp_path / "c.png", title="synthetic")
    figures.plot_lab(curve, tmp_path / "lab.png", title="synthetic")
    figures.plot_table2(synthetic_snapshot(), tmp_path / "t2.png", curve=curve)
    figures.plot_particles(synthetic_snapshot(), tmp_path / "d.png", "von_mises", curve=curve)
    assert len(captured) == 4
    for fig in captured:
        _assert_inside(fig)


def test_study_legend_beside_the_curves(captured, tmp_path):
    study = types.SimpleNamespace(name="flaw_angle", keys=["flaws.0.angle_deg"])
    curve = synthetic_curve()
    rows = [{"point": f"p{k}", "flaws.0.angle_deg": a} for k, a in enumerate((0.0, 30.0, 45.0))]
    curves = {r["point"]: {"axial_strain": curve["axial_strain"],
                           "axial_stress_MPa": curve["axial_stress_MPa"] * (1 + 0.1 * k)}
              for k, r in enumerate(rows)}
    study_figures.plot_curves(study, rows, curves, tmp_path / "curves.png")
    fig = captured[-1]
    _assert_inside(fig)
    ax = fig.axes[0]
    renderer = fig.canvas.get_renderer()
    legend, axes_box = ax.get_legend().get_window_extent(renderer), ax.get_window_extent(renderer)
    assert legend.x0 >= axes_box.x1, "the legend overlaps the plotted curves"
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["angle = 0 deg", "angle = 30 deg", "angle = 45 deg"]


def test_snapshot_titles_name_strain_and_stress(captured, tmp_path):
    curve = synthetic_curve()
    snap = dict(synthetic_snapshot(), time_s=0.003)  # the curve's time is 0.5 s x strain
    strain = 0.006
    stress = 6240.0 * strain * np.exp(-((strain / 0.009) ** 4))
    figures.plot_particles(snap, tmp_path / "d.png", "fail_mode", curve=curve)
    title = captured[-1].axes[0].title.get_text()
    assert title.startswith("damage by mechanism\n")
    assert f"axial strain {100 * strain:.3g} %" in title
    assert f"axial stress {stress:.3g} MPa" in title
    assert " ms" not in title and "fail_mode" not in title
    figures.plot_table2(snap, tmp_path / "t2.png", curve=curve)
    assert f"axial stress {stress:.3g} MPa" in captured[-1].texts[0].get_text()
    figures.plot_particles(snap, tmp_path / "plain.png", "von_mises")  # no curve: the step only
    assert captured[-1].axes[0].title.get_text() == "von Mises stress\nstep 100"
