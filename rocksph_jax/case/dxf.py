"""Specimens from CAD: a DXF drawing -> a case (specimen size and [[flaws]]), with checks.

The drawing convention (docs/cad.md has it with pictures in words):

* Units: the header variable `$INSUNITS` (4 mm, 5 cm, 6 m, 1 inch, 2 foot, 14 dm, 13 um,
  ...); a unitless drawing (0 or no header) is read as mm with a warning, unless `units=` says.
* Layer `SPECIMEN` (name configurable, case-insensitive): exactly one closed LWPOLYLINE or
  POLYLINE, an axis-aligned rectangle (the load is along the drawing's y axis). Its bottom-left
  corner becomes the case origin; width and height are its sides.
* Layer `FLAWS`: one entity per flaw, each one of
  - a closed LWPOLYLINE / POLYLINE slot: a rectangle (4 straight sides) or a stadium (two
    straight sides joined by two semicircular arcs, i.e. bulge +-1 on the end segments). Length
    = the long side of its minimum rotated rectangle (tip to tip), width = the short side,
    angle = the long axis from the drawing's x axis, centre = that rectangle's centre. A
    rectangle slot is modelled as the stadium of the same length and width (the solver's flaw
    shape; its corners round off by width / 2).
  - a LINE (tip to tip, the flaw's centre line) whose aperture is its `thickness` attribute
    (DXF group 39, in drawing units), or an open 2-vertex LWPOLYLINE whose aperture is its
    constant width (group 43: the polyline's "Global width" in CAD). Without either, the
    `default_width_mm` (2 mm, the paper's aperture) is used, with a warning.
* Other layers (dimensions, text, hatches, title block) are ignored. Blocks must be exploded.

`case_from_dxf(path)` returns a raw case dict (`meta`, `specimen`, `flaws`; every other key takes
its default or comes from `base`), already validated by `config.resolve_case` (flaws inside the
specimen with a 2 dx ligament, no overlaps, width >= dx) with errors naming the DXF entity.
`python -m rocksph_jax.case.dxf DRAWING.dxf --toml CASE.toml --preview PREVIEW.png` writes the
equivalent case file and a picture of the particles over the drawing.

Needs the optional extra `cad` (ezdxf, shapely): `pip install rocksph_jax[cad]`.
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rocksph_jax.case import config

__all__ = ["DxfFlaw", "read_drawing", "case_from_dxf", "case_toml_text", "plot_preview", "main"]

_REL_TOL = 0.02  # slot area vs its rectangle / stadium, and rectangle checks (fraction)


def _need():
    try:
        import ezdxf
        import shapely
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError(
            "reading DXF drawings needs the optional extra 'cad': pip install "
            "'rocksph_jax[cad]' (ezdxf, shapely)"
        ) from err
    return ezdxf, shapely


def _mm_per_unit(doc, units: str | None) -> tuple[float, str]:
    from ezdxf import units as u

    names = {"mm": 4, "cm": 5, "m": 6, "in": 1, "inch": 1, "ft": 2, "dm": 14, "um": 13}
    if units is not None:
        if units not in names:
            raise ValueError(f"units = {units!r}: allowed " + ", ".join(names))
        code = names[units]
    else:
        code = int(doc.header.get("$INSUNITS", 0))
        if code == 0:
            warnings.warn("DXF drawing is unitless ($INSUNITS = 0): reading it as mm (pass "
                          "units='mm'|'cm'|'m'|'in' to say otherwise)", stacklevel=3)
            return 1.0, "mm (assumed: unitless drawing)"
    try:
        factor = float(u.conversion_factor(code, 4))
    except Exception:  # noqa: BLE001 - ezdxf raises various errors for unknown codes
        raise ValueError(f"DXF $INSUNITS = {code}: unsupported unit; allowed mm, cm, m, dm, um, "
                         "inch, foot (or pass units=)") from None
    return factor, u.decode(code) if hasattr(u, "decode") else str(code)


def _outline_points(e, flat: float) -> tuple[np.ndarray, bool]:
    """Vertices (M, 2) of a (LW)POLYLINE with arcs flattened, and whether it is closed."""
    from ezdxf import path

    closed = bool(getattr(e, "closed", False) or getattr(e, "is_closed", False))
    pts = np.array([(v.x, v.y) for v in path.make_path(e).flattening(flat)], float)
    if len(pts) > 1 and np.allclose(pts[0], pts[-1]):
        closed = True
        pts = pts[:-1]
    return pts, closed


def _plain_vertices(e) -> list[tuple[float, float, float]]:
    if e.dxftype() == "LWPOLYLINE":
        return [(float(x), float(y), float(b)) for x, y, b in e.get_points("xyb")]
    return [(float(v.dxf.location.x), float(v.dxf.location.y), float(v.dxf.bulge))
            for v in e.vertices]


class DxfFlaw(dict):
    """A `[[flaws]]` entry (mm, degrees) that remembers the DXF entity it came from."""

    handle: str = ""
    kind: str = ""
    outline_mm: np.ndarray | None = None  # the drawn geometry (M, 2), specimen coordinates


def _describe(e) -> str:
    return f"DXF entity {e.dxftype()} (handle {e.dxf.handle}) on layer {e.dxf.layer!r}"


def _slot_from_polygon(pts: np.ndarray, e, scale: float) -> DxfFlaw:
    from shapely.geometry import Polygon

    poly = Polygon(pts)
    if not poly.is_valid or poly.area <= 0:
        raise ValueError(f"{_describe(e)}: the closed outline is not a simple polygon "
                         "(self-crossing or zero area); allowed a rectangle or stadium slot")
    if poly.convex_hull.area > poly.area * (1 + _REL_TOL):
        raise ValueError(f"{_describe(e)}: the slot outline is not convex; allowed a "
                         "rectangle or stadium slot")
    rect = np.array(poly.minimum_rotated_rectangle.exterior.coords)[:4]
    sides = [rect[(i + 1) % 4] - rect[i] for i in range(2)]
    lengths = [float(np.hypot(*s)) for s in sides]
    i_long = int(np.argmax(lengths))
    L, w = lengths[i_long], lengths[1 - i_long]
    d = sides[i_long]
    angle = math.degrees(math.atan2(d[1], d[0]))
    area_rect = L * w
    area_stadium = (L - w) * w + math.pi * w * w / 4
    if abs(poly.area / area_rect - 1) < _REL_TOL:
        kind = "rectangle"
    elif abs(poly.area / area_stadium - 1) < _REL_TOL:
        kind = "stadium"
    else:
        raise ValueError(
            f"{_describe(e)}: the slot is neither a rectangle nor a stadium (area "
            f"{poly.area:.6g} vs {area_rect:.6g} for a {L:.4g} x {w:.4g} rectangle and "
            f"{area_stadium:.6g} for the stadium); allowed a rectangle or stadium slot"
        )
    centre = rect.mean(axis=0)
    f = _flaw(L * scale, w * scale, angle, centre * scale, e, kind)
    f.outline_mm = np.vstack([pts, pts[:1]]) * scale
    return f


def _flaw(length_mm, width_mm, angle_deg, centre_mm, e, kind) -> DxfFlaw:
    a = (angle_deg + 90.0) % 180.0 - 90.0  # (-90, 90]: a slot has no direction
    if a == -90.0:
        a = 90.0
    f = DxfFlaw(length_mm=round(float(length_mm), 6), width_mm=round(float(width_mm), 6),
                angle_deg=round(a, 6),
                centre_mm=[round(float(c), 6) for c in centre_mm])
    f.handle, f.kind = e.dxf.handle, kind
    return f


def _flaw_from_segment(p0, p1, width_units: float | None, e, scale: float,
                       default_width_mm: float) -> DxfFlaw:
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    L = float(np.hypot(*(p1 - p0)))
    if L <= 0:
        raise ValueError(f"{_describe(e)}: zero-length flaw line")
    if width_units is None or width_units <= 0:
        warnings.warn(f"{_describe(e)}: no aperture (LINE thickness / polyline width); using "
                      f"default_width_mm = {default_width_mm}", stacklevel=4)
        width_mm = default_width_mm
    else:
        width_mm = width_units * scale
    angle = math.degrees(math.atan2(p1[1] - p0[1], p1[0] - p0[0]))
    f = _flaw(L * scale, width_mm, angle, 0.5 * (p0 + p1) * scale, e, "line")
    f.outline_mm = np.vstack([p0, p1]) * scale
    return f


def read_drawing(
    path: str | Path,
    *,
    units: str | None = None,
    specimen_layer: str = "SPECIMEN",
    flaw_layer: str = "FLAWS",
    default_width_mm: float = 2.0,
) -> dict[str, Any]:
    """Read the drawing: specimen rectangle and flaws in mm relative to the specimen's
    bottom-left corner. Returns {'width_mm', 'height_mm', 'origin_mm', 'units', 'flaws': [DxfFlaw],
    'outline_mm' (4, 2) in drawing coordinates (mm)}."""
    ezdxf, _ = _need()
    path = Path(path)
    try:
        doc = ezdxf.readfile(str(path))
    except OSError as err:
        raise ValueError(f"DXF file {str(path)!r} cannot be read: {err}") from None
    except ezdxf.DXFStructureError as err:
        raise ValueError(f"DXF file {str(path)!r} is not a valid DXF drawing: {err}") from None
    scale, unit_name = _mm_per_unit(doc, units)
    msp = doc.modelspace()
    on = lambda e, layer: e.dxf.layer.upper() == layer.upper()  # noqa: E731
    layers = sorted({e.dxf.layer for e in msp})
    outlines = [e for e in msp if on(e, specimen_layer)]
    if not outlines:
        raise ValueError(f"{path.name}: no entity on layer {specimen_layer!r} (the specimen "
                         f"outline); layers in the drawing: {layers}")
    if len(outlines) > 1:
        raise ValueError(f"{path.name}: {len(outlines)} entities on layer {specimen_layer!r}: "
                         "allowed exactly one closed polyline (the specimen rectangle)")
    out = outlines[0]
    if out.dxftype() not in ("LWPOLYLINE", "POLYLINE"):
        raise ValueError(f"{_describe(out)}: the specimen outline must be a closed LWPOLYLINE "
                         "or POLYLINE rectangle")
    pts, closed = _outline_points(out, 1e-6)
    if not closed or len(pts) != 4 or any(abs(b) > 0 for *_, b in _plain_vertices(out)):
        raise ValueError(f"{_describe(out)}: the specimen outline must be a closed rectangle "
                         f"of 4 straight sides (got {len(pts)} vertices, closed={closed})")
    x0, y0 = pts.min(axis=0)
    x1, y1 = pts.max(axis=0)
    tol = 1e-6 * max(x1 - x0, y1 - y0)
    corners = {(int(abs(x - x1) <= tol), int(abs(y - y1) <= tol)) for x, y in pts
               if (abs(x - x0) <= tol or abs(x - x1) <= tol)
               and (abs(y - y0) <= tol or abs(y - y1) <= tol)}
    if len(corners) != 4:
        raise ValueError(f"{_describe(out)}: the specimen outline is not an axis-aligned "
                         "rectangle; rotate the drawing so the specimen's sides are parallel to "
                         "the x and y axes (the load acts along y)")
    origin = np.array([x0, y0])
    flaws: list[DxfFlaw] = []
    for e in msp:
        if not on(e, flaw_layer):
            continue
        t = e.dxftype()
        if t == "LINE":
            s, f = e.dxf.start, e.dxf.end
            th = float(e.dxf.get("thickness", 0.0))
            flaws.append(_flaw_from_segment((s.x - x0, s.y - y0), (f.x - x0, f.y - y0),
                                            th, e, scale, default_width_mm))
        elif t in ("LWPOLYLINE", "POLYLINE"):
            verts = _plain_vertices(e)
            p, closed = _outline_points(e, 1e-4 * max(x1 - x0, y1 - y0))
            if closed:
                flaws.append(_slot_from_polygon(p - origin, e, scale))
            elif len(verts) == 2 and all(b == 0 for *_, b in verts):
                w = float(e.dxf.get("const_width", 0.0)) if t == "LWPOLYLINE" else float(
                    e.dxf.get("default_start_width", 0.0))
                flaws.append(_flaw_from_segment(np.array(verts[0][:2]) - origin,
                                                np.array(verts[1][:2]) - origin, w, e, scale,
                                                default_width_mm))
            else:
                raise ValueError(f"{_describe(e)}: an open polyline flaw must be one straight "
                                 "segment (2 vertices); close it for a slot outline")
        else:
            raise ValueError(f"{_describe(e)}: unsupported flaw entity; allowed LINE (with "
                             "thickness = aperture), open 2-vertex LWPOLYLINE (with width), or "
                             "a closed rectangle / stadium LWPOLYLINE")
    return {"width_mm": round(float(x1 - x0) * scale, 6),
            "height_mm": round(float(y1 - y0) * scale, 6),
            "origin_mm": (origin * scale).tolist(), "units": unit_name, "flaws": flaws,
            "outline_mm": (pts * scale).tolist(), "source": str(path)}


def case_from_dxf(
    path: str | Path,
    *,
    dx_mm: float | None = None,
    base: Mapping[str, Any] | None = None,
    name: str | None = None,
    **read_kwargs: Any,
) -> dict[str, Any]:
    """The case (raw dict: meta, specimen, flaws, plus the other sections of `base`) drawn in a
    DXF file, validated by `config.resolve_case`. `dx_mm`: particle spacing (default: the base's
    or the project default, 1 mm). `read_kwargs`: units, specimen_layer, flaw_layer,
    default_width_mm (see `read_drawing`)."""
    d = read_drawing(path, **read_kwargs)
    case: dict[str, Any] = {k: dict(v) for k, v in (base or {}).items() if k != "flaws"}
    spec = dict(case.get("specimen", {}))
    spec.update(width_mm=d["width_mm"], height_mm=d["height_mm"])
    if dx_mm is not None:
        spec["dx_mm"] = float(dx_mm)
    case["specimen"] = spec
    meta = dict(case.get("meta", {}))
    meta["name"] = name or Path(path).stem
    meta["description"] = (f"from DXF drawing {Path(path).name} (units {d['units']}): "
                           f"{d['width_mm']:g} x {d['height_mm']:g} mm, {len(d['flaws'])} flaw(s)")
    case["meta"] = meta
    case["flaws"] = [dict(f) for f in d["flaws"]]
    try:
        config.resolve_case(case)
    except ValueError as err:
        msg = str(err)
        for i, f in enumerate(d["flaws"]):
            msg = msg.replace(f"flaws[{i}]", f"flaws[{i}] (DXF {f.kind} handle {f.handle})")
        raise ValueError(f"{Path(path).name}: {msg}") from None
    return case


def case_toml_text(case: Mapping[str, Any], source: str = "") -> str:
    """A short case file for the drawing (only the keys it sets; the rest take defaults)."""
    import tomli_w

    head = ("# Case read from a DXF drawing" + (f" ({source})" if source else "") + ".\n"
            "# Units in the key names: mm, deg; coordinates from the specimen's bottom-left "
            "corner,\n# flaws as stadium slots (length tip to tip, width = aperture, angle from "
            "the horizontal).\n# Keys not written here take the defaults of docs/defaults.md.\n")
    rest = {k: v for k, v in case.items() if k != "flaws"}
    order = {k: rest[k] for k in ("meta", "specimen") if k in rest}
    order.update({k: v for k, v in rest.items() if k not in order})
    text = head + tomli_w.dumps(order)
    for f in case.get("flaws", []):
        c = ", ".join(repr(float(x)) for x in f["centre_mm"])
        text += (f"\n[[flaws]]\nlength_mm = {float(f['length_mm'])!r}\n"
                 f"width_mm = {float(f['width_mm'])!r}\nangle_deg = {float(f['angle_deg'])!r}\n"
                 f"centre_mm = [{c}]\n")
    return text


def plot_preview(case: Mapping[str, Any], path: str | Path,
                 drawing: Mapping[str, Any] | None = None) -> Path:
    """Particles of the case (grey) with the flaws' stadium outlines (red) and, if given, the
    drawing's flaw centres (black +) in specimen coordinates (mm)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from rocksph_jax.case.scenes import make_particles
    from rocksph_jax.io import atomic_path

    resolved = config.resolve_case(case)
    spec = config.specimen_from_case(resolved)
    parts = make_particles(spec)
    w, h = resolved["specimen"]["width_mm"], resolved["specimen"]["height_mm"]
    fig = Figure(figsize=(3.2 + 3.2 * w / max(h, 1e-9), 6.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    X = parts.X0 * 1e3
    in_per_mm = min(0.78 * fig.get_figheight() / (1.08 * h), 0.7 * fig.get_figwidth() / w)
    size = (0.85 * resolved["specimen"]["dx_mm"] * in_per_mm * 72.0) ** 2
    ax.scatter(X[:, 0], X[:, 1], s=size, c="0.72", lw=0, marker="s",
               label=f"{parts.n} particles, dx {resolved['specimen']['dx_mm']:g} mm")
    ax.plot([0, w, w, 0, 0], [0, 0, h, h, 0], "k-", lw=1.0, label="specimen outline")
    t = np.linspace(-np.pi / 2, np.pi / 2, 40)
    for i, f in enumerate(resolved["flaws"]):
        r, half = f["width_mm"] / 2, (f["length_mm"] - f["width_mm"]) / 2
        a = math.radians(f["angle_deg"])
        right = np.c_[half + r * np.cos(t), r * np.sin(t)]
        loop = np.vstack([right, -right, right[:1]])
        R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        xy = loop @ R.T + np.asarray(f["centre_mm"])
        ax.plot(xy[:, 0], xy[:, 1], "r-", lw=1.0, label="flaws (stadium)" if i == 0 else None)
        ax.annotate(f"{i}", f["centre_mm"], fontsize=7, color="r", xytext=(4, 4),
                    textcoords="offset points")
    if drawing is not None:
        for i, f in enumerate(drawing["flaws"]):
            if f.outline_mm is not None:
                o = np.asarray(f.outline_mm)
                ax.plot(o[:, 0], o[:, 1], "k--", lw=0.8, label="drawing" if i == 0 else None)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm, load axis)")
    ax.set_title(str(resolved["meta"]["name"]), fontsize=9)
    ax.legend(fontsize=6, loc="upper right")
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=120)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m rocksph_jax.case.dxf",
        description="Read a specimen drawing (DXF) into a rocksph case; see docs/cad.md.")
    p.add_argument("drawing", help="DXF file (layers SPECIMEN and FLAWS)")
    p.add_argument("--toml", help="write the equivalent case file here")
    p.add_argument("--preview", help="write a preview figure (particles and flaws) here")
    p.add_argument("--dx-mm", type=float, help="particle spacing (default: the case default)")
    p.add_argument("--units", help="drawing units if $INSUNITS is missing or wrong: mm, cm, m, in")
    p.add_argument("--specimen-layer", default="SPECIMEN")
    p.add_argument("--flaw-layer", default="FLAWS")
    p.add_argument("--default-width-mm", type=float, default=2.0,
                   help="aperture of LINE flaws without thickness (default 2 mm)")
    args = p.parse_args(argv)
    kw = dict(units=args.units, specimen_layer=args.specimen_layer, flaw_layer=args.flaw_layer,
              default_width_mm=args.default_width_mm)
    try:
        drawing = read_drawing(args.drawing, **kw)
        case = case_from_dxf(args.drawing, dx_mm=args.dx_mm, **kw)
    except (ValueError, ImportError) as err:
        print(f"rocksph dxf: error: {err}", file=sys.stderr)
        return 2
    print(f"{args.drawing}: {case['specimen']['width_mm']:g} x "
          f"{case['specimen']['height_mm']:g} mm specimen (units {drawing['units']}), "
          f"{len(case['flaws'])} flaw(s):")
    for i, (f, d) in enumerate(zip(case["flaws"], drawing["flaws"], strict=True)):
        print(f"  [{i}] {d.kind} (handle {d.handle}): length {f['length_mm']:g} mm, width "
              f"{f['width_mm']:g} mm, angle {f['angle_deg']:g} deg, centre {f['centre_mm']} mm")
    if args.toml:
        Path(args.toml).write_text(case_toml_text(case, Path(args.drawing).name))
        print(f"case file: {args.toml}  (rocksph run {args.toml})")
    if args.preview:
        print(f"preview: {plot_preview(case, args.preview, drawing)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
