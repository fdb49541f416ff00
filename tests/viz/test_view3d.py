"""The offline 3-D view (view3d.html): self-contained, and drawn by headless Chromium's
WebGL (SwiftShader, on the CPU) with no error raised by the page."""

import re

import numpy as np
import pytest
from matplotlib.image import imread

from coopmanip.app.build import build_run
from coopmanip.app.run import run
from coopmanip.app.scenario import load_scenario
from coopmanip.viz.view3d import write_view3d


@pytest.fixture(scope="module")
def view(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("view3d")
    scn, text = load_scenario("paper-exp-adaptive")
    out = run(scn, tmp / "run", text=text, duration=0.2, figures=False, keep_result=True, view3d=True)
    assert (tmp / "run" / "view3d.html").is_file()
    path = write_view3d(tmp / "v" / "view3d.html", build_run(scn, text).plant, out.result, title="exp <0.2 s>")
    return path


def test_view_is_self_contained(view):
    text = view.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>") and text.rstrip().endswith("</html>")
    assert "<title>exp &lt;0.2 s&gt;</title>" in text
    # Nothing loaded from elsewhere: no src/href to a URL, no external script or stylesheet.
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:|//|file:)""", text, re.I)
    assert not re.search(r"<script[^>]*\ssrc=|<link|@import", text, re.I)
    assert "MeshCat" in text and "handle_command_bytearray" in text
    assert view.stat().st_size < 3e6  # the planar WidowX pair: about 0.94 MB


def test_chromium_draws_the_view(view, tmp_path, chromium):
    # The page's own status line (filled in after two drawn frames) carries the errors it
    # caught (window "error" events and console.error): dumped with the DOM.
    dom = chromium("--dump-dom", view.resolve().as_uri()).stdout
    status = re.search(r'<pre id="view3d-status"[^>]*>([^<]*)<', dom)
    assert status is not None, dom[-2000:]
    m = re.fullmatch(r"rendered; animation ([\d.]+) s, (\d+) tracks, (\d+) meshes; errors: \[\]", status.group(1))
    assert m is not None, status.group(1)
    assert float(m.group(1)) == pytest.approx(0.19, abs=0.02)  # the logged 0.2 s (last sample 0.19 s)
    assert int(m.group(2)) == 16  # 14 moving arm shapes, the object and the desired pose

    shot = tmp_path / "shot.png"
    chromium(f"--screenshot={shot}", "--window-size=800,600", view.resolve().as_uri())
    rgb = imread(shot)[..., :3]
    assert rgb.shape[:2] == (600, 800)
    assert rgb.std() > 0.05  # not one colour
    # The arms' dark links (the WidowX's near-black bars) are drawn over the blue sky gradient
    # (left of the controls panel, which is black too: x < 540 px).
    dark = (rgb[:, :540].max(axis=2) < 0.25).mean()
    assert dark > 0.01, dark
    # The object (blue, under the translucent green ghost) is drawn: a teal patch.
    teal = (rgb[..., 1] > 0.45) & (rgb[..., 2] > 0.45) & (rgb[..., 0] < 0.3)
    assert teal.sum() > 500, teal.sum()
    assert np.isfinite(rgb).all()


def test_the_view_may_load_nothing_its_csp_refuses_and_reports_it(view, tmp_path, chromium):
    """Like the report and the sweep summary: a Content-Security-Policy that fetches nothing. An
    image from elsewhere slipped into the page is refused, and the page's status line says so."""
    text = view.read_text(encoding="utf-8")
    assert "Content-Security-Policy" in text and "default-src 'none'" in text
    assert text.index("Content-Security-Policy") < text.index("<script")  # before anything runs
    hostile = tmp_path / "hostile.html"
    hostile.write_text(text.replace("<body>", '<body>\n<img src="https://example.invalid/x.png">', 1), encoding="utf-8")
    dom = chromium("--dump-dom", hostile.resolve().as_uri()).stdout
    status = re.search(r'<pre id="view3d-status"[^>]*>([^<]*)<', dom).group(1)
    assert "CSP refused img-src https://example.invalid/x.png" in status, status


def test_report_embeds_the_view(view, tmp_path, chromium):
    from coopmanip.viz.report import write_report

    report = write_report(view.parent.parent / "report.html", "r", [], views={"paper-exp <a>": "v/view3d.html"})
    text = report.read_text(encoding="utf-8")
    assert '<iframe src="v/view3d.html" title="paper-exp &lt;a&gt;"' in text
    assert '<a href="v/view3d.html">' in text and "frame-src 'self' file:" in text
    # Without views the report stays one file with no frame (tests/test_report.py).
    assert "<iframe" not in write_report(tmp_path / "plain.html", "r", []).read_text(encoding="utf-8")
    shot = tmp_path / "report.png"
    chromium(f"--screenshot={shot}", "--window-size=800,900", report.resolve().as_uri())
    rgb = imread(shot)[..., :3]
    # The framed view is drawn (the CSP lets the file frame load): the object's teal patch.
    teal = (rgb[..., 1] > 0.45) & (rgb[..., 2] > 0.45) & (rgb[..., 0] < 0.3)
    assert teal.sum() > 300, teal.sum()


def test_time_slider_moves_the_arms(tmp_path, chromium):
    """Scrubbing (``#t=`` seeks as the slider does): a hand-made result whose first arm
    turns by 0.8 rad per joint after the first sample is drawn differently at t = 0 and at the end."""
    import copy

    scn, text = load_scenario("paper-exp-adaptive")
    out = run(scn, tmp_path / "run", text=text, duration=0.05, figures=False, keep_result=True)
    res = copy.deepcopy(out.result)
    res.agents[0].q[1:] += 0.8
    page = write_view3d(tmp_path / "v.html", build_run(scn, text).plant, res)
    shots = []
    for t in ("0", f"{res.time[-1] - res.time[0]:.6f}"):
        shot = tmp_path / f"t{t}.png"
        chromium(f"--screenshot={shot}", "--window-size=800,600", page.resolve().as_uri() + f"#t={t}")
        shots.append(imread(shot)[:, :540, :3])
    changed = (np.abs(shots[0] - shots[1]).max(axis=2) > 0.1).mean()
    assert changed > 0.01, changed


def test_a_stopped_run_shows_its_stop(tmp_path, chromium):
    """paper-exp-ppc leaves a funnel at 0.225 s: the caption says so from the start, and a red box
    is drawn around the object at the stop (at the last sample), not before."""
    scn, text = load_scenario("paper-exp-ppc")
    out = run(scn, tmp_path / "run", text=text, duration=0.5, figures=False, keep_result=True)
    assert out.result.status == "stopped"
    page = write_view3d(tmp_path / "v.html", build_run(scn, text).plant, out.result)
    body = page.read_text(encoding="utf-8")
    m = re.search(r'<div id="view3d-events"><div class="stop">([^<]*)</div></div>', body)
    assert m is not None and "left its funnel at t = 0.2250 s" in m.group(1)
    red = []
    for t in ("0", repr(float(out.result.time[-1] - out.result.time[0]))):  # exactly the last sample
        shot = tmp_path / f"t{t}.png"
        chromium(f"--screenshot={shot}", "--window-size=800,600", page.resolve().as_uri() + f"#t={t}")
        rgb = imread(shot)[40:, :540, :3]  # below the caption, left of the controls
        red.append(((rgb[..., 0] > 0.5) & (rgb[..., 1] < 0.35) & (rgb[..., 2] < 0.45)).sum())
    assert red[1] > red[0] + 1000, red  # measured 183 (the x axis) and 3477 px


def test_arms_of_one_urdf_share_their_meshes(tmp_path, chromium):
    """Four UR5: each mesh is in the page once (the other arms' copies are clone commands), the
    page is about a quarter of one carrying every copy, and Chromium still draws every arm's
    every shape."""
    import base64

    import umsgpack

    from coopmanip.models.visual import arm_visuals
    from coopmanip.viz.view3d import CLONE

    scn, text = load_scenario("paper-sim-adaptive")
    out = run(scn, tmp_path / "run", text=text, duration=0.01, figures=False, keep_result=True)
    plant = build_run(scn, text).plant
    path = write_view3d(tmp_path / "v.html", plant, out.result)
    page = path.read_text(encoding="utf-8")
    cmds = [umsgpack.unpackb(base64.b64decode(b)) for b in re.findall(r'^"([A-Za-z0-9+/=]{8,})",?$', page, re.M)]
    shapes = [arm_visuals(a) for a in plant.arms]
    meshes = sum(s.kind == "mesh" for s in shapes[0])
    sets = [c for c in cmds if c["type"] == "set_object" and "/arm" in c["path"]]
    clones = [c for c in cmds if c["type"] == CLONE]
    assert len(sets) == len(shapes[0]) and len(clones) == 3 * meshes  # arms 1-3 copy arm 0's meshes
    assert all(c["from"].startswith("/coopmanip/arm0/") for c in clones)
    assert path.stat().st_size < 4e6  # each arm with its own copy: 11.3 MB

    dom = chromium("--dump-dom", path.resolve().as_uri()).stdout
    m = re.search(r"rendered; animation [\d.]+ s, (\d+) tracks, (\d+) meshes; errors: \[\]", dom)
    assert m is not None, dom[-2000:]
    # every arm's every shape, the object and the desired pose are meshes of the scene
    assert int(m.group(2)) >= sum(len(s) for s in shapes) + 2, m.group(0)
