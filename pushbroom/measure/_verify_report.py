"""The results of `pushbroom.verify.run` and their reports.

`VerifyReport` holds one `DirectionResult` per direction, guard mode and
source, and a `TrackCheck` per track direction; `track_summary`,
`window_summary`, `table_markdown` and `table_csv` put them in words and
tables, and `write_report` writes the report folder (``verify.md``,
``verify.csv`` and a plot per direction) atomically.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from pushbroom.sensor import Sensor

__all__ = ["DirectionResult", "TrackCheck", "VerifyReport", "track_summary", "window_summary", "table_markdown",
           "table_csv", "write_report", "report_files"]


@dataclass(frozen=True)
class DirectionResult:
    """One measurement of the sweep (`pushbroom.verify.run`).

    Parameters
    ----------
    direction : float
        phi, degrees from the array direction **i** (as `theory.mtf_polar`).
    normal_angle : float
        The edge normal in image coordinates, degrees from +x.
    guard : bool
        Guard filter on (eq. (13)) or off.
    source : str
        ``"charge"`` (lattice samples) or ``"restored"`` (input grid).
    frequency, measured, theory : ndarray
        Cycles per length unit; the measured MTF; theory times the target MTF.
    cutoff : float
        ``w_cut(phi)``, cycles per length unit.
    max_error : float
        ``max |measured - theory|`` over the checked range.
    mean_beyond : float
        Mean measured MTF on ``[1.15, 1.5] w_cut`` (nan with the guard off).
    mtf50_measured, mtf50_theory : float
        Lowest frequency where the measured and the theoretical MTF fall to
        0.5, cycles per length unit (linear interpolation on `frequency`;
        nan if they do not within it).
    mtf_cut_measured, mtf_cut_theory : float
        At the cutoff (theory approached from inside the cell).
    window, taper : float
        The LSF window of the measurement: flat half-width and cosine-taper
        length, length units.
    lsf_width : float
        `lsf_half_width` at this direction: the half-width that holds all but
        `TAIL_FRACTION` of the theoretical line spread (guard off).
    checked : bool
        Whether this row takes part in pass/fail.
    passed : bool
        Whether the row meets the floors of its mode (`MAX_ERROR`, and
        `MAX_MEAN_BEYOND` where the guarded theory applies).
    warnings : tuple of str
        From the edge measurement.
    """

    direction: float
    normal_angle: float
    guard: bool
    source: str
    frequency: npt.NDArray[np.float64]
    measured: npt.NDArray[np.float64]
    theory: npt.NDArray[np.float64]
    cutoff: float
    max_error: float
    mean_beyond: float
    mtf50_measured: float
    mtf50_theory: float
    mtf_cut_measured: float
    mtf_cut_theory: float
    window: float
    taper: float
    lsf_width: float
    checked: bool
    passed: bool
    warnings: tuple[str, ...]


@dataclass(frozen=True)
class TrackCheck:
    """How a sweep checks one track direction (`pushbroom.verify.track_checks`).

    Parameters
    ----------
    name : str
        ``"across-track"`` or ``"along-track"``.
    direction : float
        phi of that direction, degrees from the array direction **i**:
        ``Sensor.across_track_direction`` or ``Sensor.along_track_direction``
        (the scan direction theta).
    measured_at : float or None
        The direction measured for it: `direction` itself, a direction
        `TRACK_SLANT_DEG` (or a multiple) off it when its edge runs along a
        lattice row, or None when it is not measured.
    reason : str
        Why it is measured elsewhere or not at all; empty when measured at
        `direction`.
    """

    name: str
    direction: float
    measured_at: float | None
    reason: str


@dataclass(frozen=True)
class VerifyReport:
    """The whole sweep (`pushbroom.verify.run`).

    Parameters
    ----------
    sensor : Sensor
        The sensor verified.
    sigma : float
        Gaussian blur of the target edge, pixels.
    size : int
        Side of the input edge image, pixels.
    pixel_size : float
        Input pixel size, in the sensor's length unit.
    tail_fraction : float
        The share of the line spread each window's flat part was sized to
        leave out (`TAIL_FRACTION`).
    directions : tuple of float
        The directions measured, degrees from the array direction.
    skipped : tuple of float
        Default directions left out because the edge ran along a lattice row.
    results : tuple of DirectionResult
        One per direction, guard mode and source, in that order.
    track : tuple of TrackCheck
        How the across- and along-track directions were checked.
    """

    sensor: Sensor
    sigma: float
    size: int
    pixel_size: float
    tail_fraction: float
    directions: tuple[float, ...]
    skipped: tuple[float, ...]
    results: tuple[DirectionResult, ...]
    track: tuple[TrackCheck, ...] = ()

    @property
    def passed(self) -> bool:
        """True when every checked row passes."""
        return all(r.passed for r in self.results if r.checked)

    def rows(self) -> list[dict[str, object]]:
        """The table as a list of dicts (one per result)."""
        out = []
        for r in self.results:
            out.append(
                {
                    "direction_deg": r.direction,
                    "normal_deg": r.normal_angle,
                    "guard": "on" if r.guard else "off",
                    "source": r.source,
                    "cutoff": r.cutoff,
                    "max_error": r.max_error,
                    "mean_beyond": r.mean_beyond,
                    "mtf50_measured": r.mtf50_measured,
                    "mtf50_theory": r.mtf50_theory,
                    "mtf_cut_measured": r.mtf_cut_measured,
                    "mtf_cut_theory": r.mtf_cut_theory,
                    "window": r.window,
                    "taper": r.taper,
                    "result": ("pass" if r.passed else "FAIL") if r.checked else "info",
                }
            )
        return out


def _same_direction(a: float, b: float) -> bool:
    """Whether the directions `a` and `b` (degrees) are one line (equal modulo 180)."""
    return abs((a - b + 90.0) % 180.0 - 90.0) < 1e-9


def track_summary(report: VerifyReport) -> str:
    """One line per track direction: where it was measured, the result, why it was measured elsewhere.

    Parameters
    ----------
    report : VerifyReport
        A sweep of `pushbroom.verify.run`, with its `TrackCheck` of the
        across- and along-track directions.

    Returns
    -------
    str
        Lines ending in a newline; empty when the report has no track checks.

    Examples
    --------
    >>> from pushbroom import Sensor
    >>> from pushbroom.verify import run
    >>> s = Sensor.from_fill_factors(4.0, fill_factor=0.9, duty_cycle=0.8)   # scan at 90 deg
    >>> rep = run(s, directions=[30.0], size=128, guards=(False,), sources=("charge",))
    >>> print(track_summary(rep), end="")
    across-track (phi = 0, perpendicular to the scan): not checked: not among the directions given
    along-track (phi = 90, the scan direction theta): not checked: not among the directions given
    """
    lines = []
    for t in report.track:
        what = "the scan direction theta" if t.name == "along-track" else "perpendicular to the scan"
        head = f"{t.name} (phi = {t.direction:g}, {what}): "
        if t.measured_at is None:
            lines.append(head + f"not checked: {t.reason}")
            continue
        rows = [r for r in report.results if r.checked and _same_direction(r.direction, t.measured_at)]
        result = "PASS" if rows and all(r.passed for r in rows) else "FAIL"
        where = "" if not t.reason else f" at phi = {t.measured_at:g}: {t.reason}"
        lines.append(head + result + where)
    return "".join(line + "\n" for line in lines)


def window_summary(report: VerifyReport) -> str:
    """One line saying which LSF windows the report's measurements used.

    Parameters
    ----------
    report : VerifyReport
        A sweep of `pushbroom.verify.run`; its rows' ``window``, ``taper``
        and ``lsf_width`` are read.

    Returns
    -------
    str
        The range of the rows' flat half-widths and tapers (length units)
        against the width the theoretical line spread needs
        (``lsf_width``), and how many rows had a shorter window; no newline.

    Examples
    --------
    >>> from pushbroom import Sensor, verify
    >>> sensor = Sensor.from_fill_factors(4.0, fill_factor=0.9, duty_cycle=0.8)
    >>> report = verify.run(sensor, directions=[30.0], size=128, guards=(False,), sources=("charge",))
    >>> window_summary(report).split(":")[0]
    'LSF window (flat half-width + taper, length units)'
    """
    rs = report.results
    if not rs:
        return "LSF window: no measurement"
    w = [r.window for r in rs]
    t = [r.taper for r in rs]
    lw = [r.lsf_width for r in rs]
    short = sum(1 for r in rs if r.window < r.lsf_width * (1 - 1e-9))
    return (
        f"LSF window (flat half-width + taper, length units): {min(w):.4g}-{max(w):.4g} + {min(t):.4g}-{max(t):.4g}; "
        f"the theoretical line spread (guard off) needs {min(lw):.4g}-{max(lw):.4g} to hold all but "
        f"{report.tail_fraction:g} of its area"
        + (f"; {short} rows have a shorter window (image too small: increase the size)" if short else "")
    )


def _fmt(x):
    return "-" if (isinstance(x, float) and math.isnan(x)) else (f"{x:.4f}" if isinstance(x, float) else str(x))


def table_markdown(report: VerifyReport) -> str:
    """The report's table as GitHub markdown (one row per direction, guard mode and source).

    Parameters
    ----------
    report : VerifyReport
        A sweep of `pushbroom.verify.run`, one table row per `DirectionResult`.

    Returns
    -------
    str
        A header line of column names (`VerifyReport.rows`' keys), a
        separator, then one line per result, each ending in a newline.

    Examples
    --------
    >>> from pushbroom import Sensor, verify
    >>> rep = verify.run(Sensor.from_fill_factors(4.0, fill_factor=0.9, duty_cycle=0.8), directions=[30.0],
    ...                  size=128, guards=(False,), sources=("charge",))
    >>> print(table_markdown(rep).splitlines()[2].split("|")[-2].strip())
    pass
    """
    rows = report.rows()
    cols = list(rows[0]) if rows else []
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r[c]) for c in cols) + " |")
    return "\n".join(lines) + "\n"


def table_csv(report: VerifyReport) -> str:
    """The report's table as CSV (frequencies in cycles per length unit).

    Parameters
    ----------
    report : VerifyReport
        The sweep whose rows (`VerifyReport.rows`) are written, numbers in full
        precision (``repr``), nan as ``nan``.

    Returns
    -------
    str
        A header line of column names, then one line per result.
    """
    rows = report.rows()
    cols = list(rows[0]) if rows else []
    out = [",".join(cols)]
    for r in rows:
        out.append(",".join(("nan" if isinstance(r[c], float) and math.isnan(r[c]) else
                             (repr(r[c]) if isinstance(r[c], float) else str(r[c]))) for c in cols))
    return "\n".join(out) + "\n"


def write_report(report: VerifyReport, directory: str | os.PathLike, *, plots: bool = True,
                 overwrite: bool = True) -> list[Path]:
    """Write ``verify.csv``, ``verify.md`` and (optionally) one plot per direction into `directory`.

    Parameters
    ----------
    report : VerifyReport
        A sweep of `pushbroom.verify.run`.
    directory : str or os.PathLike
        Created if missing (its parent must exist).
    plots : bool, default True
        Also write ``verify_phiDDD.DD.png`` per direction (matplotlib):
        measured against theory for each guard mode and source.
    overwrite : bool, default True
        Replace a report already in `directory`: the files its ``verify.md``
        lists are removed and the new ones put in their place (other files
        of the folder stay). With False a folder holding a report is an
        error.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    FileExistsError
        If `directory` holds a report and `overwrite` is False.
    OSError
        If the folder cannot be created or written (full disk, read-only):
        one line naming it.

    Notes
    -----
    The report is written into a temporary folder beside `directory` and
    moved into place when complete, under a lock, so a failure leaves no
    partial report and two writers never mix their files.
    ``verify.md`` lists the report's files (its manifest).

    Examples
    --------
    >>> import tempfile
    >>> from pushbroom import Sensor, verify
    >>> kw = dict(directions=[30.0], size=128, guards=(False,), sources=("charge",))
    >>> rep = verify.run(Sensor.from_fill_factors(4.0, fill_factor=0.9, duty_cycle=0.8), **kw)
    >>> [p.name for p in write_report(rep, tempfile.mkdtemp(), plots=False)]
    ['verify.md', 'verify.csv']
    """
    from pushbroom._shared.atomic import OutputFolder

    d = Path(directory)
    names = ["verify.md", "verify.csv"] + ([_plot_name(phi) for phi in report.directions] if plots else [])
    with OutputFolder(d, overwrite=overwrite, names=names, previous=report_files) as out:
        s = report.sensor
        head = (
            f"# Edge-MTF verification\n\nsensor: {s.to_dict()}\n\n"
            f"target: Gaussian-blurred edge, sigma {report.sigma:g} px, {report.size} x {report.size} px, "
            f"pixel size {report.pixel_size:g}\n\nskipped (edge along a lattice row): "
            f"{', '.join(f'{x:g}' for x in report.skipped) or 'none'}\n\n"
            + "".join(f"- {line}\n" for line in track_summary(report).splitlines()) + "\n"
            f"{window_summary(report)}\n\n"
            f"result: {'PASS' if report.passed else 'FAIL'}\n\n"
            f"{_FILES_LINE}{', '.join(names)}\n\n"
        )
        out.file("verify.md").write_text(head + table_markdown(report), encoding="utf-8")
        out.file("verify.csv").write_text(table_csv(report), encoding="utf-8")
        if plots:
            _write_plots(report, out)
        # the manifest goes in last: a reader that sees it sees the whole report
        out.commit(names[2:] + ["verify.csv", "verify.md"])
    return [d / name for name in names]


#: The line of ``verify.md`` that lists the report's files.
_FILES_LINE = "files: "


def _plot_name(phi: float) -> str:
    return f"verify_phi{phi:06.2f}.png"


def _write_plots(report: VerifyReport, out) -> None:
    """One figure per direction into the `OutputFolder` `out`: measured against theory, a panel per row."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for phi in report.directions:
        rs = [r for r in report.results if r.direction == phi]
        fig, axes = plt.subplots(1, len(rs), figsize=(4 * len(rs), 3.2), squeeze=False)
        for ax, r in zip(axes[0], rs):
            ax.plot(r.frequency, r.theory, "k-", lw=1, label="theory")
            ax.plot(r.frequency, r.measured, "r--", lw=1, label="measured")
            ax.axvline(r.cutoff, color="0.6", lw=0.8)
            ax.set_title(f"phi {phi:g}, {r.source}, guard {'on' if r.guard else 'off'}", fontsize=8)
            ax.set_xlabel("cycles per length unit", fontsize=8)
            ax.set_ylim(-0.02, 1.05)
            ax.legend(fontsize=7)
        fig.tight_layout()
        try:
            fig.savefig(out.file(_plot_name(phi)), dpi=90)
        finally:
            plt.close(fig)


def report_files(directory: str | os.PathLike) -> set[str]:
    """The files of the report in `directory`, as its ``verify.md`` lists them (empty if none).

    Parameters
    ----------
    directory : str or os.PathLike
        A folder that may hold a report of `write_report`.

    Returns
    -------
    set of str
        The file names its ``verify.md`` lists, ``verify.md`` included
        (names with a ``/`` and ``.``, ``..`` left out); ``verify.md`` and
        ``verify.csv`` for a ``verify.md`` without a files line; empty when
        the folder holds no ``verify.md`` of a verification report.
    """
    # a FIFO or device named verify.md is never opened
    from pushbroom._shared.atomic import _read_regular

    raw = _read_regular(Path(directory) / "verify.md")
    # its head, where the files line is (a character cut at the end of the head is dropped)
    head = "" if raw is None else raw[:1 << 16].decode("utf-8", errors="ignore")
    if not head.startswith("# Edge-MTF verification"):
        return set()
    for line in head.splitlines():
        if line.startswith(_FILES_LINE):
            names = {n.strip() for n in line[len(_FILES_LINE):].split(",")}
            return {n for n in names if n and "/" not in n and n not in (".", "..")} | {"verify.md"}
    return {"verify.md", "verify.csv"}  # a report without a files line: its tables
