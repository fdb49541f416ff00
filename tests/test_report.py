"""The HTML report: one self-contained file, claims marked, text escaped, atomic write,
and rendered by headless Chromium (which CI installs: ``make system-deps-test``)."""

import base64
import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.image import imread

from coopmanip.viz import report
from coopmanip.viz.report import Claim, write_report

RED = (1.0, 0.0, 0.0)


def red_png(path: Path, size=(4.0, 2.0), dpi=100) -> Path:
    """A PNG that is one solid red block (easy to find in a screenshot)."""
    fig = Figure(figsize=size, dpi=dpi, facecolor=RED)
    FigureCanvasAgg(fig)
    fig.savefig(path, format="png", facecolor=RED)
    return path


@pytest.fixture
def pngs(tmp_path):
    return [red_png(tmp_path / "a.png"), red_png(tmp_path / "b.png", size=(2.0, 1.0))]


def sample(tmp_path, pngs, **kw):
    claims = [
        Claim("PPC errors stay in their funnels", "max |e|/rho = 0.86", True, figures=[pngs[0]]),
        Claim(
            "torques <= 150 N m",
            "max |tau| = 201 N m",
            False,
            note="earlier PPC <g_s = 1> & t < 1 ms",
            figures=[pngs[1]],
        ),
        Claim("experiment on hardware", "-", None, note="no hardware"),
    ]
    args = dict(
        title="Reproduction <Verginis et al.> & co",
        claims=claims,
        scenario_table=[
            {"scenario": "ppc_sim", "duration": "40 s"},
            {"scenario": "<script>alert(1)</script>", "duration": "1 s", "extra": "a&b"},
        ],
        figures={"PPC <simulation>": [pngs[0]]},
        notes=["dt = 1 ms", 'x < y & "quoted"'],
    )
    args.update(kw)
    return write_report(tmp_path / "out" / "report.html", **args)


def test_single_self_contained_file(tmp_path, pngs):
    path = sample(tmp_path, pngs)
    assert path == tmp_path / "out" / "report.html"
    assert sorted(p.name for p in path.parent.iterdir()) == ["report.html"]  # no side files, no temp files
    text = path.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>") and text.rstrip().endswith("</html>")
    # Nothing external: no http(s) or protocol-relative src/href, no scripts, no links to stylesheets.
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:|//)""", text, re.I)
    assert not re.search(r"<script|<link|<iframe|@import|url\(", text, re.I)
    srcs = re.findall(r'<img[^>]*\ssrc="([^"]*)"', text)
    assert len(srcs) == 2 and all(s.startswith("data:image/png;base64,") for s in srcs)
    # The embedded data are the PNG files, each once; internal links point at them.
    assert sorted(base64.b64decode(s.split(",", 1)[1]) for s in srcs) == sorted(p.read_bytes() for p in pngs)
    for href in re.findall(r'href="([^"]*)"', text):
        assert href.startswith("#") and f'id="{href[1:]}"' in text
    assert "<style>" in text and "Content-Security-Policy" in text


def test_claims_are_marked(tmp_path, pngs):
    text = sample(tmp_path, pngs).read_text(encoding="utf-8")
    rows = re.findall(r'<tr id="claim-(\d)">(.*?)</tr>', text, re.S)
    verdicts = {n: re.search(r'<td class="verdict (\w+)">([^<]*)</td>', row).groups() for n, row in rows}
    assert verdicts == {"1": ("ok", "holds"), "2": ("fail", "does not hold"), "3": ("na", "not evaluated")}
    assert "holds: 1" in text and "does not hold: 1" in text and "not evaluated: 1" in text
    assert report.verdict(None) == ("not evaluated", "na")
    with pytest.raises(TypeError):
        report.verdict("yes")


def test_text_is_escaped(tmp_path, pngs):
    text = sample(tmp_path, pngs).read_text(encoding="utf-8")
    assert "<script>" not in text and "&lt;script&gt;alert(1)&lt;/script&gt;" in text
    assert "<title>Reproduction &lt;Verginis et al.&gt; &amp; co</title>" in text
    assert "earlier PPC &lt;g_s = 1&gt; &amp; t &lt; 1 ms" in text
    assert "x &lt; y &amp; &quot;quoted&quot;" in text
    assert "<h2>PPC &lt;simulation&gt;</h2>" in text
    assert "<td>a&amp;b</td>" in text
    # The scenario table's columns are the union of the rows' keys, in order.
    assert re.search(r"<th>scenario</th><th>duration</th><th>extra</th>", text)


def test_failed_write_leaves_no_partial_file(tmp_path, pngs, monkeypatch):
    path = sample(tmp_path, pngs)
    before = path.read_bytes()
    # A missing or non-PNG figure fails before anything is written.
    with pytest.raises(FileNotFoundError):
        sample(tmp_path, pngs, figures={"x": [tmp_path / "missing.png"]})
    (tmp_path / "fake.png").write_text("not a png")
    with pytest.raises(ValueError, match="not a PNG"):
        sample(tmp_path, pngs, figures={"x": [tmp_path / "fake.png"]})

    # A failure at the rename: the old report stays whole, the temporary file is removed.
    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(report.os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        sample(tmp_path, pngs, title="new")
    assert path.read_bytes() == before
    assert sorted(p.name for p in path.parent.iterdir()) == ["report.html"]
    # A fresh path: no file at all after the failure.
    with pytest.raises(OSError):
        write_report(tmp_path / "fresh" / "r.html", "t", [])
    assert list((tmp_path / "fresh").iterdir()) == []


def test_claim_figures_not_in_a_section_get_their_own(tmp_path, pngs):
    text = sample(tmp_path, pngs, figures={}).read_text(encoding="utf-8")
    assert "<h2>Figures of the claims</h2>" in text
    assert len(re.findall(r"<img ", text)) == 2


def test_chromium_renders_the_report(tmp_path, pngs, chromium):
    path = sample(tmp_path, pngs)
    shot = tmp_path / "shot.png"
    out = chromium(f"--screenshot={shot}", "--window-size=1280,2000", path.resolve().as_uri())
    assert shot.exists(), out.stderr[-2000:]
    img = imread(shot)
    assert img.shape[:2] == (2000, 1280), img.shape
    rgb = img[..., :3]
    non_white = (rgb < 0.95).any(axis=2).mean()
    assert non_white > 0.02, f"screenshot nearly blank ({non_white:.4f} non-white)"
    # The embedded figure is drawn: the 400 x 200 px solid red PNG shows up (scaled at most to the page width).
    red = (rgb[..., 0] > 0.9) & (rgb[..., 1] < 0.1) & (rgb[..., 2] < 0.1)
    assert red.sum() > 0.5 * 400 * 200, red.sum()

    # The verdict colours of the CSS are applied (green "holds" and red "does not hold" cells).
    def has(color_hex):
        c = np.array([int(color_hex[i : i + 2], 16) for i in (0, 2, 4)]) / 255
        return int((np.abs(rgb - c) < 0.02).all(axis=2).sum())

    assert has("dafbe1") > 200 and has("ffebe9") > 200
