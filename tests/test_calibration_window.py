"""`rocksph calibrate --window auto [--post-drop F]`: where the auto window ends on a measured
curve, how the option is checked, and that it reaches the built curve (tiny scene, no fit)."""

from __future__ import annotations

import numpy as np
import pytest

from calibration import cli, make_synthetic
from tests.test_calibration_cli import CURVE, _argv


def test_auto_window_reaches_post_drop_past_the_main_drop():
    """`--window auto` ends the stations at the first strain after the peak below half of it,
    times 1 + post (default 0.75), capped at the curve's end; a curve that never falls keeps
    its whole range."""
    from calibration import options, parts

    assert parts.POST_DROP_FRACTION == options.DEFAULT_POST_DROP == 0.75
    e = np.linspace(0.0, 0.01, 101)  # fraction; stress 0 .. 20 MPa at 0.3 %, 4 MPa from 0.4 %
    s = np.where(e <= 0.003, 20e6 * e / 0.003, np.where(e < 0.004, 20e6 - 16e6 * (e - 0.003)
                                                        / 0.001, 4e6))
    first_below = e[np.flatnonzero((e > 0.003) & (s < 10e6))[0]]
    assert parts.station_window(e, s, 0.15) == pytest.approx(first_below * 1.15)
    assert parts.station_window(e, s) == pytest.approx(first_below * 1.75)  # the default
    assert parts.station_window(e, s, 10.0) == pytest.approx(0.01)
    assert parts.station_window(e, 1e6 * e) == pytest.approx(0.01)


@pytest.mark.parametrize("extra, msg", [
    (("--window", "auto", "--post-drop", "-0.1"), "^--post-drop = -0.1 is out of range: allowed"),
    (("--window", "full", "--post-drop", "0.5"),
     "^--post-drop 0.5 with --window full: allowed only with"),
])
def test_cli_post_drop_is_checked(tmp_path, extra, msg):
    with pytest.raises(ValueError, match=msg):
        cli.main_calibrate(cli.parse_args(_argv(tmp_path / "w", *extra)))


def test_cli_post_drop_moves_the_stations_and_the_run_end(tmp_path):
    """The option reaches the built curve: the stations (and the run) end at the window of
    `station_window(..., F)` on the measured curve."""
    from calibration import curves, options, parts, transforms

    e, s = curves.load_curve(CURVE, "fraction")
    specs = transforms.specs(list(make_synthetic.TRUTH))
    for post in ("0.15", "0.75"):
        args = cli.parse_args(_argv(tmp_path / "b", "--window", "auto", "--post-drop", post))
        options.check_args(args)
        part = cli._build(args, specs, {})[0]
        end = parts.station_window(e, s, float(post))
        assert part.final_strain == pytest.approx(end, rel=1e-5)
        assert part.problem.stations.strain[-1] <= end * (1 + 1e-9)
        assert part.problem.stations.strain[-1] > 0.9 * end
