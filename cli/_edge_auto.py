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


def nyquist_label(m) -> str:
    """What the "MTF at Nyquist" column holds for this edge."""
    return m.nyquist_label


def theory_curve(m, sensor, guard: bool):
    """Eq. (21) (`theory.mtf_polar`) on the edge's frequencies along its normal, and its MTF50."""
    import numpy as np

    from pushbroom import theory

    phi = m.normal_angle - sensor.array_angle
    t = np.asarray(theory.mtf_polar(sensor, m.frequency, phi, guard=guard), dtype=float)
    k = np.nonzero(t <= 0.5)[0]
    t50 = math.nan
    if k.size and k[0] > 0:
        j = k[0]
        f0, f1, a, b = m.frequency[j - 1], m.frequency[j], t[j - 1], t[j]
        t50 = float(f0 + (a - 0.5) / (a - b) * (f1 - f0))
    return t, t50


def edge_record(e, *, curves: bool = True, sensor=None, guard: bool = True) -> dict:
    """One measured edge as a JSON-ready dict."""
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
    if sensor is not None:
        t, t50 = theory_curve(m, sensor, guard)
        out["theory_mtf50"] = _f(t50)
    if curves:
        out["frequency"] = [float(v) for v in m.frequency]
        out["mtf"] = [_f(v) for v in m.mtf]
        if sensor is not None:
            out["theory_mtf"] = [float(v) for v in t]
    return out


def rejected_record(e) -> dict:
    return {
        "id": e.id,
        "center": [float(v) for v in e.center],
        "normal_angle": float(e.normal_angle),
        "length": float(e.length),
        "contrast": _f(e.contrast),
        "reason": e.reason,
    }


def survey_json(survey, unit: str, *, sensor=None, guard: bool = True) -> dict:
    out = {
        "unit": unit,
        "frequency_unit": "cycles per " + unit,
        "edges": [edge_record(e, sensor=sensor, guard=guard) for e in survey.edges],
        "rejected": [rejected_record(e) for e in survey.rejected],
    }
    if sensor is not None:
        out["theory"] = "eq. (21) along each edge's normal (pushbroom.theory.mtf_polar), guard " + (
            "on" if guard else "off")
    return out


def _csv_cell(v) -> str:
    if v is None:
        return "nan"
    if isinstance(v, float):
        return f"{v:.8g}"
    if isinstance(v, str):
        return '"' + v.replace('"', "'") + '"' if ("," in v or ";" in v or '"' in v) else v
    return str(v)


def table_csv(survey, unit: str) -> str:
    lines = [
        "# edges found and measured by pushbroom edge-mtf --auto",
        f"# positions and lengths in {unit}; frequencies in cycles per {unit}; angles in degrees",
        "# normal_angle: from +x towards +y, dark to bright; edge_angle: from the nearest lattice row",
        ",".join(TABLE_COLUMNS),
    ]
    for e in survey.edges:
        r = edge_record(e, curves=False)
        row = {**r, "center_x": r["center"][0], "center_y": r["center"][1], "warnings": "; ".join(r["warnings"])}
        lines.append(",".join(_csv_cell(row[c]) for c in TABLE_COLUMNS))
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


def run_auto(args, data, positions, pixel_size, window, *, paths, mask=None) -> int:
    """Find, measure and report every edge; `paths` holds the checked outputs."""
    from pushbroom import edge

    sensor = None
    if getattr(args, "sensor", None) is not None:
        from pushbroom import load_sensor

        sensor = load_sensor(args.sensor)
    guard = getattr(args, "guard", True)
    survey = edge.measure_edges(data, positions=positions, pixel_size=pixel_size, window=window, mask=mask)
    unit = "px" if positions is None and pixel_size == 1.0 else "length unit"
    unit = getattr(args, "unit_name", None) or unit
    obj = survey_json(survey, unit, sensor=sensor, guard=guard)
    csv_path, plot_path, curves_path, dir_path, report = (paths.get(k) for k in
                                                          ("csv", "plot", "curves", "directions", "report"))

    def overview():
        from pushbroom.measure.edge._plots import survey_overview

        return survey_overview(data, survey, positions=positions, pixel_size=pixel_size)

    def directions():
        from pushbroom.measure.edge._plots import survey_directions

        return survey_directions(survey, sensor=sensor, guard=guard)

    loose = {k: v for k, v in (("--csv", csv_path), ("--curves", curves_path), ("--plot", plot_path),
                                ("--direction-plot", dir_path)) if v is not None}
    if loose:   # every file or none, each exclusive unless --overwrite
        with output_files(list(loose.values()), overwrite=args.overwrite, what=list(loose)) as files:
            if csv_path is not None:
                files.temp(csv_path).write_text(table_csv(survey, unit), encoding="utf-8")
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
            folder.file("edges.csv").write_text(table_csv(survey, unit), encoding="utf-8")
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
