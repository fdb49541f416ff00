"""The standalone HTML report: the paper's claims with measured verdicts, scenarios, figures, notes.

Everything is in ONE file.

The file needs nothing else: figures are embedded as base64 PNG ``data:`` URIs,
the CSS is inline, and a Content-Security-Policy forbids loading anything from
outside (no scripts, fonts or remote images). Every piece of text is
HTML-escaped. The file is written through :func:`coopmanip.io.outputs.atomic_write`
(a temporary name in the same folder, then renamed), so a reader never sees a
half-written report and a failure leaves the previous report (if any) untouched.

Example::

    from coopmanip.viz.report import Claim, write_report
    write_report("out/report.html", "Reproduction", [
        Claim("PPC errors stay in their funnels", "max |e|/rho = 0.86", True, figures=[Path("ppc_pose_errors.png")]),
        Claim("torques below 150 N m", "max |tau| = 201 N m", False, note="earlier PPC, t < 1 ms"),
        Claim("experiment", "-", None),
    ], scenario_table=[{"scenario": "ppc", "duration": "40 s"}],
       figures={"PPC": [Path("ppc_pose_errors.png")]}, notes=["dt = 1 ms"])
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import logging
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..io.outputs import atomic_write

__all__ = [
    "CSS",
    "Claim",
    "csp_meta",
    "escape",
    "png_data_uri",
    "render_report",
    "verdict",
    "write_html",
    "write_report",
]

log = logging.getLogger(__name__)

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@dataclass
class Claim:
    """One claim of the paper and what this run measured.

    ``claim``: the paper's statement; ``measured``: our number. ``holds``:
    True (the measurement supports the claim), False (it does not), None (not
    evaluated). ``figures``: PNG files that show it (embedded in the report;
    linked from the claims table). ``control_model``: how the controller was
    run when it was checked (e.g. "sampled, ZOH at 1 kHz"; "" unknown).
    """

    claim: str
    measured: str
    holds: bool | None
    note: str = ""
    figures: list[Path] = field(default_factory=list)
    control_model: str = ""


def verdict(holds: bool | None) -> tuple[str, str]:
    """``(text, css class)`` for a claim's ``holds``: "holds", "does not hold", "not evaluated"."""
    if holds is None:
        return "not evaluated", "na"
    if holds is True:
        return "holds", "ok"
    if holds is False:
        return "does not hold", "fail"
    raise TypeError(f"Claim.holds must be True, False or None, got {holds!r}")


CSS = """
:root { color-scheme: light; }
body { font-family: "DejaVu Sans", "Helvetica Neue", Arial, sans-serif; margin: 2em auto; max-width: 72em;
       padding: 0 1.5em; color: #1a1a1a; background: #ffffff; line-height: 1.45; }
h1 { font-size: 1.7em; margin-bottom: 0.2em; }
h2 { font-size: 1.3em; border-bottom: 2px solid #d0d7de; padding-bottom: 0.2em; margin-top: 1.8em; }
.meta { color: #57606a; font-size: 0.9em; margin-top: 0; }
table { border-collapse: collapse; width: 100%; margin: 0.8em 0; font-size: 0.92em; }
th, td { border: 1px solid #d0d7de; padding: 0.35em 0.6em; text-align: left; vertical-align: top; }
th { background: #f0f3f6; }
tr:nth-child(even) td { background: #fafbfc; }
td.verdict { font-weight: bold; white-space: nowrap; }
td.verdict.ok, span.ok { color: #0a5c2b; background: #dafbe1; }
td.verdict.fail, span.fail { color: #82071e; background: #ffebe9; }
td.verdict.na, span.na { color: #57606a; background: #eaeef2; font-style: italic; }
span.badge { padding: 0.1em 0.5em; border-radius: 0.6em; font-weight: bold; margin-right: 0.5em; }
figure { margin: 1.2em 0; padding: 0.6em; border: 1px solid #d0d7de; border-radius: 6px; }
figure img { max-width: 100%; height: auto; display: block; margin: 0 auto; }
figcaption { font-size: 0.85em; color: #57606a; margin-top: 0.4em; text-align: center; }
ul.notes li { margin: 0.3em 0; }
a { color: #0969da; }
"""


def png_data_uri(data: bytes, name: object = "figure") -> str:
    """A ``data:image/png;base64,...`` URI of PNG bytes (ValueError naming ``name`` if not a PNG)."""
    if not data.startswith(_PNG_MAGIC):
        raise ValueError(f"report figure {name}: not a PNG file")
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _read_png(path: Path) -> str:
    return png_data_uri(Path(path).read_bytes(), path)


def escape(s: object) -> str:
    """``str(s)`` HTML-escaped, quotes included (safe in text and in attribute values)."""
    return html.escape(str(s), quote=True)


_e = escape


def csp_meta(frames: bool = False) -> str:
    """The ``<meta>`` Content-Security-Policy of a standalone page: nothing may be fetched
    (images only from ``data:`` URIs, styles only inline); ``frames``: also frames of local files."""
    return (
        '<meta http-equiv="Content-Security-Policy" content="default-src \'none\'; img-src data:; '
        "style-src 'unsafe-inline'" + ("; frame-src 'self' file:" if frames else "") + '">'
    )


def write_html(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through :func:`~coopmanip.io.outputs.atomic_write`
    (whole or absent; fsynced before the rename); returns ``path``."""
    path = Path(path)
    with atomic_write(path) as tmp, open(tmp, "x", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    return path


def _figure_sections(
    figures: Mapping[str, Sequence[Path]], claims: Sequence[Claim]
) -> tuple[list[tuple[str, list[Path]]], dict[Path, str], dict[Path, str]]:
    """``(sections, anchors, embedded)``: each PNG is embedded once, claims link to it; figures
    named only by claims get their own section."""
    anchors: dict[Path, str] = {}
    sections: list[tuple[str, list[Path]]] = [(str(sec), [Path(p) for p in paths]) for sec, paths in figures.items()]
    extra = [
        Path(p)
        for c in claims
        for p in c.figures
        if Path(p).resolve() not in {q.resolve() for _, ps in sections for q in ps}
    ]
    if extra:
        sections.append(("Figures of the claims", list(dict.fromkeys(extra))))
    embedded: dict[Path, str] = {}
    for _, paths in sections:
        for p in paths:
            key = p.resolve()
            if key not in anchors:
                anchors[key] = f"fig-{len(anchors) + 1}"
                embedded[key] = _read_png(p)
    return sections, anchors, embedded


def _claims_html(claims: Sequence[Claim], anchors: Mapping[Path, str]) -> list[str]:
    """The claims' heading, their verdict counts and table."""
    counts = {"ok": 0, "fail": 0, "na": 0}
    rows = []
    for n, c in enumerate(claims, 1):
        text, cls = verdict(c.holds)
        counts[cls] += 1
        links = ", ".join(f'<a href="#{anchors[Path(p).resolve()]}">{_e(Path(p).name)}</a>' for p in c.figures)
        rows.append(
            f'<tr id="claim-{n}"><td>{n}</td><td>{_e(c.claim)}</td><td>{_e(c.measured)}</td>'
            f"<td>{_e(c.control_model)}</td>"
            f'<td class="verdict {cls}">{_e(text)}</td><td>{_e(c.note)}</td><td>{links}</td></tr>'
        )
    out = [
        "<h2>Claims</h2>",
        (
            f'<p><span class="badge ok">holds: {counts["ok"]}</span>'
            f'<span class="badge fail">does not hold: {counts["fail"]}</span>'
            f'<span class="badge na">not evaluated: {counts["na"]}</span></p>'
        ),
    ]
    if not rows:
        return [*out, "<p>No claims.</p>"]
    head = (
        "<thead><tr><th>#</th><th>Paper statement</th><th>Our number</th><th>Control model</th>"
        "<th>Verdict</th><th>Note</th><th>Figures</th></tr></thead>"
    )
    return [*out, "<table>", head, "<tbody>", *rows, "</tbody>", "</table>"]


def _table_html(heading: str, table: Sequence[Mapping[str, str]]) -> list[str]:
    """One headed table, its columns the union of the rows' keys in order."""
    cols = list(dict.fromkeys(k for row in table for k in row))
    out = [
        f"<h2>{_e(heading)}</h2>",
        "<table>",
        "<thead><tr>" + "".join(f"<th>{_e(k)}</th>" for k in cols) + "</tr></thead>",
        "<tbody>",
    ]
    out += ["<tr>" + "".join(f"<td>{_e(row.get(k, ''))}</td>" for k in cols) + "</tr>" for row in table]
    return [*out, "</tbody>", "</table>"]


def _figures_html(sections, anchors, embedded, captions: Mapping[str, str]) -> list[str]:
    out = []
    for sec, paths in sections:
        out.append(f"<h2>{_e(sec)}</h2>")
        done = set()
        for p in paths:
            key = p.resolve()
            if key in done:
                continue
            done.add(key)
            cap = captions.get(p.name)
            out.append(
                f'<figure id="{anchors[key]}"><img src="{embedded[key]}" alt="{_e(p.name)}">'
                f"<figcaption>{_e(p.name)}{': ' + _e(cap) if cap else ''}</figcaption></figure>"
            )
    return out


def _views_html(views: Mapping[str, str]) -> list[str]:
    # The 3-D views are files beside the report (one per scenario, 1 to 15 MB each: too
    # large to inline all), embedded by <iframe> and linked for a full window.
    out = ["<h2>3-D views (drag to orbit; Open Controls, Animations: play, pause, time)</h2>"]
    for name, href in views.items():
        out.append(
            f'<figure class="view3d"><iframe src="{_e(href)}" title="{_e(name)}" width="100%" height="480" '
            f'loading="lazy"></iframe><figcaption>{_e(name)}: <a href="{_e(href)}">{_e(href)}</a>'
            "</figcaption></figure>"
        )
    return out


def render_report(
    title: str,
    claims: Sequence[Claim],
    scenario_table: Sequence[Mapping[str, str]] = (),
    figures: Mapping[str, Sequence[Path]] | None = None,
    notes: Sequence[str] = (),
    captions: Mapping[str, str] | None = None,
    tables: Mapping[str, Sequence[Mapping[str, str]]] | None = None,
    views: Mapping[str, str] | None = None,
) -> str:
    """The report's HTML text (see :func:`write_report`). Reads and embeds the figures."""
    from .. import __version__

    sections, anchors, embedded = _figure_sections(dict(figures or {}), claims)
    out = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        csp_meta(frames=bool(views)),
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{_e(title)}</title>",
        f"<style>{CSS}</style>",
        "</head>",
        "<body>",
        f"<h1>{_e(title)}</h1>",
        (
            f'<p class="meta">Generated by coopmanip {_e(__version__)} on '
            f"{_e(_dt.datetime.now(_dt.UTC).isoformat(timespec='seconds'))}.</p>"
        ),
        *_claims_html(claims, anchors),
    ]
    for heading, table in (("Scenarios", scenario_table), *(tables or {}).items()):
        if table:
            out += _table_html(heading, table)
    out += _figures_html(sections, anchors, embedded, dict(captions or {}))
    if views:
        out += _views_html(views)
    if notes:
        out += ["<h2>Notes</h2>", '<ul class="notes">', *(f"<li>{_e(n)}</li>" for n in notes), "</ul>"]
    out += ["</body>", "</html>", ""]
    return "\n".join(out)


def write_report(
    path: str | os.PathLike,
    title: str,
    claims: Sequence[Claim],
    scenario_table: Sequence[Mapping[str, str]] = (),
    figures: Mapping[str, Sequence[Path]] | None = None,
    notes: Sequence[str] = (),
    captions: Mapping[str, str] | None = None,
    tables: Mapping[str, Sequence[Mapping[str, str]]] | None = None,
    views: Mapping[str, str] | None = None,
) -> Path:
    """Write the standalone HTML report to ``path`` atomically and return ``path``.

    ``claims``: the claims table, verdicts shown as "holds", "does not hold"
    or "not evaluated". ``scenario_table``: rows (dicts of strings); the
    columns are the keys in order of first appearance. ``figures``: section
    title -> PNG paths, embedded as data URIs (a missing or non-PNG file
    raises before anything is written). ``notes``: free text, one item each.
    ``captions``: figure file name -> caption (after the name; e.g. the paper
    figure it regenerates). ``tables``: more tables after the scenarios',
    heading -> rows, laid out as ``scenario_table``. ``views``: scenario -> a 3-D view's
    path relative to the report (:mod:`~coopmanip.viz.view3d`), embedded by ``<iframe>``.
    """
    path = Path(path)
    text = render_report(title, claims, scenario_table, figures, notes, captions, tables, views)
    write_html(path, text)
    log.info(
        "wrote report %s (%d claims, %d figures, %.1f kB)",
        path,
        len(claims),
        len(re.findall(r"<figure ", text)),
        len(text) / 1e3,
    )
    return path
