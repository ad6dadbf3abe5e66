"""``pushbroom edge-mtf IMAGE --auto``, run in-process."""

import json

import numpy as np
import pytest

from pushbroom import targets
from pushbroom_cli.main import main

#: The chart's edges against exp(-2 pi^2 s^2 f^2) on [0, 0.5] cy/px (16-bit PNG).
FLOOR = 1e-3


@pytest.fixture(scope="module")
def chart(tmp_path_factory):
    from pushbroom.io import write_image

    img, rects = targets.square_chart(384, count=2, angles=[4.0, 13.0, 22.0, 37.0], sigma=0.8)
    path = tmp_path_factory.mktemp("chart") / "chart.png"
    write_image(path, img, encoding="linear")
    return path, targets.rectangle_edges(rects)


def test_auto_json_has_every_edge_with_its_curve(chart, capsys):
    path, truth = chart
    assert main(["edge-mtf", str(path), "--auto", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"edges", "rejected"}
    assert len(out["edges"]) == len(truth)
    for e in out["edges"]:
        assert set(e) >= {"id", "center", "normal_angle", "length", "frequency", "mtf", "mtf50", "warnings"}
        f, m = np.array(e["frequency"]), np.array(e["mtf"], dtype=float)
        assert np.max(np.abs(m - targets.edge_mtf(f, sigma=0.8))[f <= 0.5]) <= FLOOR
        assert e["mtf50"] == pytest.approx(float(np.sqrt(np.log(2) / (2 * np.pi ** 2 * 0.8 ** 2))), rel=2e-3)
        # the centre lies on a true side
        assert min(np.hypot(*(np.array(t["center"]) - e["center"])) for t in truth) < 60
    assert [e["id"] for e in out["edges"]] == sorted(e["id"] for e in out["edges"])


def test_auto_pixel_size_reports_length_units(chart, capsys):
    path, truth = chart
    assert main(["edge-mtf", str(path), "--auto", "--json", "--pixel-size", "0.5"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["unit"] == "length unit"
    e = out["edges"][0]
    assert max(e["frequency"]) == pytest.approx(2.0)  # one cycle per sample spacing of 0.5
    assert e["mtf50"] == pytest.approx(float(np.sqrt(np.log(2) / (2 * np.pi ** 2 * 0.8 ** 2))) / 0.5, rel=2e-3)


def test_auto_report_and_outputs(chart, tmp_path, capsys):
    path, truth = chart
    rep = tmp_path / "rep"
    table, curves, over, dirs = (tmp_path / n for n in ("t.csv", "c.csv", "o.png", "d.png"))
    assert main(["edge-mtf", str(path), "--auto", "--report", str(rep), "--csv", str(table), "--curves", str(curves),
                 "--plot", str(over), "--direction-plot", str(dirs)]) == 0
    out = capsys.readouterr().out
    assert f"{len(truth)} edges measured" in out
    assert sorted(p.name for p in rep.iterdir()) == sorted(
        ["edges.csv", "edges.json", "curves.csv", "overview.png", "mtf50_direction.png"])
    rows = [ln for ln in table.read_text().splitlines() if not ln.startswith("#")]
    assert rows[0].startswith("id,center_x,center_y,normal_angle,length,contrast,mtf50,mtf_at_nyquist")
    assert len(rows) == len(truth) + 1
    crow = [ln for ln in curves.read_text().splitlines() if not ln.startswith("#")]
    assert crow[0] == "id,frequency,mtf" and len(crow) == 1 + 129 * len(truth)
    for p in (over, dirs, rep / "overview.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # exclusive: a second run refuses to replace anything without --overwrite
    assert main(["edge-mtf", str(path), "--auto", "--report", str(rep)]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["edge-mtf", str(path), "--auto", "--report", str(rep), "--overwrite"]) == 0


@pytest.mark.parametrize("extra,message", [
    (["--auto", "--roi", "0,0,64,64"], "--roi and --auto"),
    (["--curves", "x.csv"], "--curves needs --auto"),
    (["--report", "r"], "--report needs --auto"),
    (["--auto", "--curves", "x.txt"], "--curves must end in"),
])
def test_auto_bad_options(chart, tmp_path, capsys, extra, message):
    path, _ = chart
    extra = [str(tmp_path / a) if a in ("x.csv", "x.txt", "r") else a for a in extra]
    assert main(["edge-mtf", str(path), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and "Traceback" not in err[0]
    assert list(tmp_path.iterdir()) == []
