"""``pushbroom edge-mtf IMAGE --auto``: every straight edge found, measured, reported."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ._common import dump_json, output_files, output_folder
from ._options import note, say

#: Files of ``--report DIR``.
REPORT_FILES = ("edges.csv", "edges.json", "curves.csv", "overview.png", "mtf50_direction.png")

TABLE_COLUMNS = ("id", "center_x", "center_y", "normal_angle", "length", "contrast", "mtf50", "mtf_at_nyquist",
                 "nyquist", "nyquist_label", "edge_angle", "oversampling", "method", "warnings")


def _f(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _plain(v):
    """A field's value as plain JSON: numbers (non-finite as None), lists, dicts of dataclasses."""
    import dataclasses

    import numpy as np

    if v is None or isinstance(v, (bool, str)):
        return v
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return _f(v)
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_plain(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v)]
    return str(v)


def found_fields(edge, out: dict) -> dict:
    """`out` with every field of the `FoundEdge` `edge` it does not hold yet, in field order."""
    import dataclasses

    for f in dataclasses.fields(edge):
        if f.name not in out:
            out[f.name] = _plain(getattr(edge, f.name))
    return out


def nyquist_label(m) -> str:
    """What the "MTF at Nyquist" column holds for this edge."""
    return m.nyquist_label


def expectation_of(sensor, guard: bool = True):
    """The `Expectation` of ``--sensor`` on an image file (eq. (21) alone), None without a sensor."""
    if sensor is None or not hasattr(sensor, "array_angle"):
        return sensor
    from ._edge_folder import Expectation

    return Expectation(sensor, guard=guard)


def theory_record(m, expect) -> dict:
    """Eq. (21) beside one measurement, and theory x scene where the scene's MTF is known (curves and MTF50)."""
    from pushbroom.measure._crossing import level_crossing   # the MTF50 search of the library's curves

    t = expect.theory(m.frequency, m.normal_angle)
    out = {"theory_mtf50": _f(level_crossing(m.frequency, t)), "theory_mtf": [float(v) for v in t]}
    if expect.scene_mtf is not None:
        e = expect.expected(m.frequency, m.normal_angle)
        out["expected_mtf50"] = _f(level_crossing(m.frequency, e))
        out["expected_mtf"] = [float(v) for v in e]
    f_nyq = m.nyquist_read
    e_nyq = float(expect.expected([f_nyq], m.normal_angle)[0]) if math.isfinite(f_nyq) else math.nan
    out["expected_at_nyquist"] = _f(e_nyq)
    out["error_at_nyquist"] = _f(m.mtf_at_nyquist - e_nyq)
    return out


def edge_record(e, *, curves: bool = True, sensor=None, guard: bool = True) -> dict:
    """One measured edge as a JSON-ready dict: the measurement, then every other `FoundEdge` field.

    `sensor`: a `Sensor` (eq. (21), `guard`) or an `Expectation`; its
    curves are added beside the measured one.
    """
    m = e.result
    out = {
        "id": e.id,
        "center": [float(v) for v in e.edge.center],
        "normal_angle": float(m.normal_angle),
        "length": float(e.edge.length),
        "contrast": float(m.contrast),
        "mtf50": _f(m.mtf50),
        "mtf_at_nyquist": _f(m.mtf_at_nyquist),
        "nyquist": _f(m.nyquist),
        "nyquist_label": nyquist_label(m),
        "edge_angle": float(m.edge_angle),
        "oversampling": float(m.oversampling),
        "method": m.method,
        "cnr": _f(m.contrast / m.noise) if m.noise > 0 else None,
        "half_width": float(e.edge.half_width),
        "warnings": list(m.warnings),
    }
    found_fields(e.edge, out)
    expect = expectation_of(sensor, guard)
    theory = theory_record(m, expect) if expect is not None else {}
    if not curves:
        theory = {k: v for k, v in theory.items() if not k.endswith("_mtf")}
    out.update(theory)
    if curves:
        out["frequency"] = [float(v) for v in m.frequency]
        out["mtf"] = [_f(v) for v in m.mtf]
    return out


def rejected_record(e) -> dict:
    """One rejected edge as a JSON-ready dict: where it is, why, then every other `FoundEdge` field."""
    return found_fields(e, {
        "id": e.id,
        "center": [float(v) for v in e.center],
        "normal_angle": float(e.normal_angle),
        "length": float(e.length),
        "contrast": _f(e.contrast),
        "reason": e.reason,
    })


def survey_json(survey, unit: str, *, sensor=None, guard: bool = True) -> dict:
    """The JSON of a survey: unit, the measured edges (with their curves) and the rejected ones."""
    expect = expectation_of(sensor, guard)
    out = {
        "unit": unit,
        "frequency_unit": "cycles per " + unit,
        "edges": [edge_record(e, sensor=expect) for e in survey.edges],
        "rejected": [rejected_record(e) for e in survey.rejected],
    }
    if expect is not None:
        out["theory"] = expect.describe()
        out["guard"] = expect.guard
        out["scene_mtf"] = expect.scene
    return out


def _csv_cell(v) -> str:
    if v is None:
        return "nan"
    if isinstance(v, float):
        return f"{v:.8g}"
    if isinstance(v, str):
        return '"' + v.replace('"', "'") + '"' if ("," in v or ";" in v or '"' in v) else v
    return str(v)


def _flat(name: str, value) -> list[tuple[str, object]]:
    """The CSV cells of one record field: a point (x, y) as two columns, a list as one ``;``-joined cell."""
    if isinstance(value, list) and len(value) == 2 and all(not isinstance(v, (list, dict)) for v in value):
        return [(name + "_x", value[0]), (name + "_y", value[1])]
    if isinstance(value, (list, dict)):
        return [(name, "; ".join(str(v) for v in value) if isinstance(value, list) else json_text(value))]
    return [(name, value)]


def json_text(value) -> str:
    """A nested field as compact JSON text (one CSV cell)."""
    import json

    return json.dumps(value, separators=(",", ":"), allow_nan=False)


#: Keys of an edge record that the table leaves out: the curves (curves.csv holds them).
_NOT_IN_TABLE = {"center", "frequency", "mtf", "theory_mtf", "expected_mtf"}


def _extra_cells(r: dict) -> list[tuple[str, object]]:
    """The cells of a record beyond `TABLE_COLUMNS`: every other field, in record order."""
    cells = []
    for k, v in r.items():
        if k not in TABLE_COLUMNS and k not in _NOT_IN_TABLE:
            cells += _flat(k, v)
    return cells


def _empty_columns(sensor=None) -> list[str]:
    """The extra columns of a table without edges: those `edge_record` gives a measured edge.

    The measurement's own ``cnr`` and ``half_width``, then every other field
    of `FoundEdge` (a point as two columns), then, with `sensor`, the
    theory's figures (`theory_record`).
    """
    import dataclasses

    from pushbroom.edge import FoundEdge

    cols = ["cnr", "half_width"]
    for f in dataclasses.fields(FoundEdge):
        if f.name not in TABLE_COLUMNS and f.name not in _NOT_IN_TABLE and f.name not in cols:
            # the annotations are strings (postponed evaluation): "npt.NDArray[np.float64]" for a point
            vector = "ndarray" in str(f.type).lower() or "tuple[float, float]" in str(f.type)
            cols += [f.name + "_x", f.name + "_y"] if vector else [f.name]
    expect = expectation_of(sensor)
    if expect is not None:
        cols += ["theory_mtf50"] + (["expected_mtf50"] if expect.scene_mtf is not None else [])
        cols += ["expected_at_nyquist", "error_at_nyquist"]
    return cols


def table_csv(survey, unit: str, *, sensor=None) -> str:
    """The per-edge table: `TABLE_COLUMNS`, then every other field of the edge record (`edge_record`)."""
    records = [edge_record(e, curves=False, sensor=sensor) for e in survey.edges]
    extra = [k for k, _ in _extra_cells(records[0])] if records else _empty_columns(sensor)
    lines = [
        "# edges found and measured by pushbroom edge-mtf --auto",
        f"# positions and lengths in {unit}; frequencies in cycles per {unit}; angles in degrees",
        "# normal_angle: from +x towards +y, dark to bright; edge_angle: from the nearest lattice row",
        ",".join(list(TABLE_COLUMNS) + extra),
    ]
    for r in records:
        row = {**r, "center_x": r["center"][0], "center_y": r["center"][1], "warnings": "; ".join(r["warnings"])}
        cells = dict(_extra_cells(r))
        lines.append(",".join([_csv_cell(row[c]) for c in TABLE_COLUMNS] + [_csv_cell(cells.get(c)) for c in extra]))
    return "\n".join(lines) + "\n"


def curves_csv(survey, unit: str) -> str:
    lines = [
        "# MTF of every measured edge along its normal (long form: one row per edge and frequency)",
        f"# frequency in cycles per {unit}; mtf normalised to 1 at zero frequency",
        "id,frequency,mtf",
    ]
    for e in survey.edges:
        for f, v in zip(e.result.frequency, e.result.mtf):
            lines.append(f"{e.id},{f:.10g},{v:.10g}")
    return "\n".join(lines) + "\n"


def rejected_csv_lines(survey):
    return [f"rejected {e.id} at ({e.center[0]:.1f}, {e.center[1]:.1f}): {e.reason}" for e in survey.rejected]


#: The manifest of a report folder: ``edges.json`` lists the files the run wrote (``files``), so that
#: ``--overwrite`` replaces those and nothing else of the folder.
REPORT_MANIFEST = "edges.json"


def report_previous(folder) -> set[str]:
    """The files a previous ``--report`` run wrote into `folder`, as its ``edges.json`` lists them."""
    from pushbroom._shared.atomic import manifest_names

    return manifest_names(folder, REPORT_MANIFEST)


def check_report_dir(path: str | None, overwrite: bool) -> Path | None:
    """Refuse, before any work, a ``--report`` folder the run cannot commit into (`_atomic.check_folder`).

    An existing folder is written into: only the report's own files are
    replaced (with `overwrite`), whatever else it holds stays.
    """
    if path is None:
        return None
    from pushbroom._shared import atomic as _atomic

    return _atomic.check_folder(Path(path), what="--report", overwrite=overwrite, names=REPORT_FILES,
                                previous=report_previous, hint="pass --overwrite to replace them")


def _save_figure(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    try:
        fig.savefig(path, dpi=100)
    finally:
        plt.close(fig)


def _expectation(args, expect):
    """The theory the edges stand beside: a folder's (`expect`), that of ``--sensor``, or None."""
    if expect is not None:
        return expect
    if getattr(args, "sensor", None) is None:
        return None
    from pushbroom import load_sensor

    return expectation_of(load_sensor(args.sensor), getattr(args, "guard", True))


def _directions_figure(survey, expect, unit: str):
    """The MTF50-against-direction figure, with theory x scene where the scene's MTF is known."""
    from pushbroom.edge import survey_directions

    shown = None if unit == "length unit" else unit
    if expect is None:
        return survey_directions(survey, unit=shown)
    return survey_directions(survey, sensor=expect.sensor, guard=expect.guard, guard_cell=expect.guard_cell,
                             scene_mtf=expect.scene_mtf, unit=shown)


def _print_theory(obj: dict, expect) -> None:
    """What the edges stand beside, and how far from it they are at Nyquist (human output)."""
    print(f"beside: {expect.describe()}")
    errors = [abs(e["error_at_nyquist"]) for e in obj["edges"] if e.get("error_at_nyquist") is not None]
    if errors:
        print(f"|measured - expected| at Nyquist: median {sorted(errors)[len(errors) // 2]:.4f}, "
              f"largest {max(errors):.4f} ({len(errors)} edges)")


def run_auto(args, data, positions, pixel_size, window, *, paths, mask=None, expect=None) -> int:
    """Find, measure and report every edge; `paths` holds the checked outputs.

    `expect`: the `Expectation` of a simulate folder's samples (else that of ``--sensor``, if given).
    """
    from pushbroom import edge

    expect = _expectation(args, expect)
    scene = getattr(args, "scene", None)   # a file's scene: its integer codes known (as one ROI's)
    survey = edge.measure_edges(data if scene is None else scene, positions=positions, pixel_size=pixel_size,
                                window=window, mask=mask)
    unit = "px" if positions is None and pixel_size == 1.0 else "length unit"
    unit = getattr(args, "unit_name", None) or unit
    # the JSON record only where it is written or read (the report, --json, the theory's summary)
    obj = survey_json(survey, unit, sensor=expect) if (args.json or paths.get("report") is not None
                                                       or expect is not None) else None
    csv_path, plot_path, curves_path, dir_path, report = (paths.get(k) for k in
                                                          ("csv", "plot", "curves", "directions", "report"))

    def overview():
        from pushbroom.edge import survey_overview

        return survey_overview(data, survey, positions=positions, pixel_size=pixel_size,
                               unit=None if unit == "length unit" else unit)

    def directions():
        return _directions_figure(survey, expect, unit)

    loose = {k: v for k, v in (("--csv", csv_path), ("--curves", curves_path), ("--plot", plot_path),
                                ("--direction-plot", dir_path)) if v is not None}
    if loose:   # every file or none, each exclusive unless --overwrite
        with output_files(list(loose.values()), overwrite=args.overwrite, what=list(loose)) as files:
            if csv_path is not None:
                files.temp(csv_path).write_text(table_csv(survey, unit, sensor=expect), encoding="utf-8")
            if curves_path is not None:
                files.temp(curves_path).write_text(curves_csv(survey, unit), encoding="utf-8")
            if plot_path is not None:
                _save_figure(overview(), files.temp(plot_path))
            if dir_path is not None:
                _save_figure(directions(), files.temp(dir_path))
            files.commit()
    if report is not None:
        import pushbroom

        manifest = {"pushbroom_version": pushbroom.__version__, "files": list(REPORT_FILES), **obj}
        with output_folder(report, overwrite=args.overwrite, names=REPORT_FILES, previous=report_previous,
                           what="--report") as folder:
            folder.file("edges.csv").write_text(table_csv(survey, unit, sensor=expect), encoding="utf-8")
            folder.file("curves.csv").write_text(curves_csv(survey, unit), encoding="utf-8")
            _save_figure(overview(), folder.file("overview.png"))
            _save_figure(directions(), folder.file("mtf50_direction.png"))
            folder.file(REPORT_MANIFEST).write_text(dump_json(manifest), encoding="utf-8")
            # the manifest last: a reader that sees edges.json sees the whole report
            folder.commit([n for n in REPORT_FILES if n != REPORT_MANIFEST] + [REPORT_MANIFEST])
    written = [str(path) for path in (csv_path, curves_path, plot_path, dir_path, report) if path is not None]
    if args.json:
        print(dump_json({**obj, "written": written}), end="")
    else:
        funit = "cycles/px" if unit == "px" else f"cycles per {unit}"
        print(f"{len(survey.edges)} edges measured, {len(survey.rejected)} rejected (frequencies in {funit})")
        print(f"{'id':>4} {'center x':>9} {'center y':>9} {'normal':>8} {'length':>7} {'contrast':>9} "
              f"{'MTF50':>7} {'MTF@Nyq':>7}  flags")
        for e in survey.edges:
            m = e.result
            print(f"{e.id:>4} {e.edge.center[0]:9.1f} {e.edge.center[1]:9.1f} {m.normal_angle:8.2f} "
                  f"{e.edge.length:7.1f} {m.contrast:9.4g} {m.mtf50:7.4f} {m.mtf_at_nyquist:7.4f}  "
                  f"{len(m.warnings) or ''}")
        if expect is not None:
            _print_theory(obj, expect)
        for path in written:
            say(args, f"wrote {path}")
    lines = rejected_csv_lines(survey)
    if len(lines) <= 20:
        for line in lines:
            note(args, line)
    else:  # a scene: the reasons by kind (the table and JSON list every one)
        kinds = {}
        for e in survey.rejected:
            kind = e.reason.split(":")[0]
            kinds[kind] = kinds.get(kind, 0) + 1
        note(args, f"rejected {len(lines)} segments: "
             + ", ".join(f"{k} ({n})" for k, n in sorted(kinds.items(), key=lambda kv: -kv[1])))
    for e in survey.edges:
        for w in e.result.warnings:
            print(f"pushbroom edge-mtf: warning: edge {e.id}: {w}", file=sys.stderr)
    return 0
