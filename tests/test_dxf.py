"""DXF drawings -> cases: a drawing made here with ezdxf (specimen rectangle away from the origin,
flaws as stadium / rectangle slots and as LINE / wide polyline) gives exactly the particles of the
equivalent hand-written TOML case; units from $INSUNITS; the drawing convention is enforced."""

from __future__ import annotations

import math

import numpy as np
import pytest

ezdxf = pytest.importorskip("ezdxf")
pytest.importorskip("shapely")

from rocksph_jax.case import config, dxf  # noqa: E402
from rocksph_jax.case.scenes import make_particles  # noqa: E402

ORIGIN = (120.0, -35.0)  # where the specimen's bottom-left corner sits in the drawing (mm)

EQUIVALENT_TOML = """
[meta]
name = "drawn"
[specimen]
width_mm = 50.0
height_mm = 100.0
dx_mm = 1.0
[[flaws]]
length_mm = 14.0
width_mm = 2.0
angle_deg = 45.0
centre_mm = [25.0, 50.0]
[[flaws]]
length_mm = 10.0
width_mm = 2.0
angle_deg = 0.0
centre_mm = [15.0, 20.0]
[[flaws]]
length_mm = 12.0
width_mm = 2.0
angle_deg = -30.0
centre_mm = [33.0, 78.0]
[[flaws]]
length_mm = 8.0
width_mm = 1.5
angle_deg = 60.0
centre_mm = [38.0, 30.0]
"""


def _stadium(msp, L, w, ang, c, layer="FLAWS"):
    a = math.radians(ang)
    d, n = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
    h, r = (L - w) / 2, w / 2
    c = np.asarray(c)
    pts = [(*(c - h * d - r * n), 0.0), (*(c + h * d - r * n), 1.0), (*(c + h * d + r * n), 0.0),
           (*(c - h * d + r * n), 1.0)]
    return msp.add_lwpolyline(pts, format="xyb", close=True, dxfattribs={"layer": layer})


def _rect(msp, L, w, ang, c, layer="FLAWS"):
    a = math.radians(ang)
    d, n = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
    c = np.asarray(c)
    signs = ((-1, -1), (1, -1), (1, 1), (-1, 1))
    pts = [tuple(c + s * L / 2 * d + t * w / 2 * n) for s, t in signs]
    return msp.add_lwpolyline(pts, close=True, dxfattribs={"layer": layer})


def make_drawing(path, unit_code=4, scale=1.0, outline=None):
    """The EQUIVALENT_TOML specimen drawn in units of `scale` mm ($INSUNITS = unit_code)."""
    doc = ezdxf.new()
    doc.header["$INSUNITS"] = unit_code
    msp = doc.modelspace()
    ox, oy = ORIGIN
    at = lambda x, y: ((ox + x) / scale, (oy + y) / scale)  # noqa: E731
    corners = outline or [at(0, 0), at(50, 0), at(50, 100), at(0, 100)]
    msp.add_lwpolyline(corners, close=True, dxfattribs={"layer": "Specimen"})
    _stadium(msp, 14 / scale, 2 / scale, 45.0, at(25, 50))
    msp.add_line(at(10, 20), at(20, 20), dxfattribs={"layer": "FLAWS", "thickness": 2 / scale})
    _rect(msp, 12 / scale, 2 / scale, -30.0 + 180.0, at(33, 78))  # drawn the other way round
    a = math.radians(60)
    p0 = at(38 - 4 * math.cos(a), 30 - 4 * math.sin(a))
    p1 = at(38 + 4 * math.cos(a), 30 + 4 * math.sin(a))
    msp.add_lwpolyline([p1, p0], dxfattribs={"layer": "FLAWS", "const_width": 1.5 / scale})
    msp.add_text("specimen A, dimensions in mm", dxfattribs={"layer": "TEXT"})
    msp.add_circle(at(-20, -20), 3.0, dxfattribs={"layer": "TITLE"})  # other layers: ignored
    doc.saveas(path)
    return path


@pytest.mark.parametrize("unit_code, scale", [(4, 1.0), (5, 10.0), (6, 1000.0)])
def test_drawing_round_trips_to_the_toml_particles(tmp_path, unit_code, scale):
    f = make_drawing(tmp_path / "drawn.dxf", unit_code, scale)
    case = dxf.case_from_dxf(f, dx_mm=1.0)
    kinds = [fl.kind for fl in dxf.read_drawing(f)["flaws"]]
    assert kinds == ["stadium", "line", "rectangle", "line"]
    toml = tmp_path / "equivalent.toml"
    toml.write_text(EQUIVALENT_TOML)
    want = config.load_case(toml)
    got = config.resolve_case(case)
    for a, b in zip(got["flaws"], want["flaws"], strict=True):
        for k in ("length_mm", "width_mm", "angle_deg"):
            assert a[k] == pytest.approx(b[k], abs=1e-5), k
        assert a["centre_mm"] == pytest.approx(b["centre_mm"], abs=1e-5)
    pa = make_particles(config.specimen_from_case(got))
    pb = make_particles(config.specimen_from_case(want))
    assert pa.n == pb.n and pa.n < 5000
    np.testing.assert_array_equal(pa.lattice_index, pb.lattice_index)
    np.testing.assert_array_equal(pa.X0, pb.X0)
    # the written TOML reloads to the same case and builds
    out = tmp_path / "from_dxf.toml"
    out.write_text(dxf.case_toml_text(case, f.name))
    again = config.load_case(out)
    assert again["flaws"] == got["flaws"] and again["specimen"] == got["specimen"]


def test_cli_writes_toml_and_preview(tmp_path, capsys):
    f = make_drawing(tmp_path / "drawn.dxf")
    rc = dxf.main([str(f), "--toml", str(tmp_path / "c.toml"), "--preview",
                   str(tmp_path / "p.png"), "--dx-mm", "1"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "4 flaw(s)" in text and "stadium" in text and "rectangle" in text
    assert (tmp_path / "p.png").stat().st_size > 1000
    assert config.load_case(tmp_path / "c.toml")["specimen"]["height_mm"] == 100.0


def test_rocksph_case_and_run_take_dxf(tmp_path, capsys):
    """`rocksph case/run --dxf`: the drawing's specimen and flaws, the rest from --set; a flaw
    override next to the drawing and a restart with a drawing are refused (exit 2)."""
    import tomllib

    from rocksph_jax import cli

    f = make_drawing(tmp_path / "drawn.dxf")
    rc = cli.main(["case", "--dxf", str(f), "--set", "material.cohesion_MPa=12",
                   "--set", "specimen.dx_mm=1.25"])
    assert rc == 0
    case = tomllib.loads(capsys.readouterr().out)
    assert case["material"]["cohesion_MPa"] == 12.0 and case["specimen"]["dx_mm"] == 1.25
    assert len(case["flaws"]) == 4 and case["specimen"]["width_mm"] == 50.0
    assert cli.main(["case", "--dxf", str(f), "--set", "flaws.0.angle_deg=10"]) == 2
    assert "not allowed with --dxf" in capsys.readouterr().err
    assert cli.main(["run", "--restart", str(tmp_path / "x.h5"), "--dxf", str(f)]) == 2
    assert "--dxf" in capsys.readouterr().err


def test_base_case_sections_are_kept(tmp_path):
    f = make_drawing(tmp_path / "drawn.dxf")
    case = dxf.case_from_dxf(f, base={"material": {"cohesion_MPa": 20.0},
                                      "specimen": {"dx_mm": 0.5}}, dx_mm=None,
                             default_width_mm=2.0)
    assert case["material"]["cohesion_MPa"] == 20.0
    assert case["specimen"]["dx_mm"] == 0.5 and case["specimen"]["width_mm"] == 50.0


def test_rotated_outline_is_refused(tmp_path):
    c, s = math.cos(0.1), math.sin(0.1)
    rot = [(0, 0), (50 * c, 50 * s), (50 * c - 100 * s, 50 * s + 100 * c), (-100 * s, 100 * c)]
    f = make_drawing(tmp_path / "rot.dxf", outline=rot)
    with pytest.raises(ValueError, match="axis-aligned"):
        dxf.case_from_dxf(f)


def test_convention_errors(tmp_path):
    doc = ezdxf.new()
    doc.header["$INSUNITS"] = 4
    msp = doc.modelspace()
    msp.add_lwpolyline([(0, 0), (50, 0), (50, 100), (0, 100)], close=True,
                       dxfattribs={"layer": "SPECIMEN"})
    msp.add_circle((25, 50), 3.0, dxfattribs={"layer": "FLAWS"})
    doc.saveas(tmp_path / "circle.dxf")
    with pytest.raises(ValueError, match="unsupported flaw entity"):
        dxf.case_from_dxf(tmp_path / "circle.dxf")
    doc = ezdxf.new()
    doc.modelspace().add_line((0, 0), (1, 1), dxfattribs={"layer": "FLAWS"})
    doc.saveas(tmp_path / "no_outline.dxf")
    with pytest.raises(ValueError, match="no entity on layer 'SPECIMEN'"):
        dxf.case_from_dxf(tmp_path / "no_outline.dxf")
    # a flaw outside the specimen: named with its DXF handle
    doc = ezdxf.new()
    doc.header["$INSUNITS"] = 4
    msp = doc.modelspace()
    msp.add_lwpolyline([(0, 0), (50, 0), (50, 100), (0, 100)], close=True,
                       dxfattribs={"layer": "SPECIMEN"})
    msp.add_line((40, 50), (60, 50), dxfattribs={"layer": "FLAWS", "thickness": 2.0})
    doc.saveas(tmp_path / "outside.dxf")
    with pytest.raises(ValueError, match=r"flaws\[0\] \(DXF line handle"):
        dxf.case_from_dxf(tmp_path / "outside.dxf")
    # a triangle is no slot
    doc = ezdxf.new()
    msp = doc.modelspace()
    doc.header["$INSUNITS"] = 4
    msp.add_lwpolyline([(0, 0), (50, 0), (50, 100), (0, 100)], close=True,
                       dxfattribs={"layer": "SPECIMEN"})
    msp.add_lwpolyline([(20, 50), (30, 50), (25, 53)], close=True, dxfattribs={"layer": "FLAWS"})
    doc.saveas(tmp_path / "tri.dxf")
    with pytest.raises(ValueError, match="neither a rectangle nor a stadium"):
        dxf.case_from_dxf(tmp_path / "tri.dxf")


def test_unitless_drawing_warns_and_reads_mm(tmp_path):
    f = make_drawing(tmp_path / "u.dxf", unit_code=0)
    with pytest.warns(UserWarning, match="unitless"):
        case = dxf.case_from_dxf(f)
    assert case["specimen"]["width_mm"] == 50.0
    case = dxf.case_from_dxf(make_drawing(tmp_path / "cm.dxf", 0, 10.0), units="cm")
    assert case["specimen"]["height_mm"] == 100.0
