"""The set-up's own files: `make reproduce` reruns into what it wrote, refuses a folder of yours
unless OVERWRITE=1, creates out/ first; the main job's system packages are not the tests'.
Dry runs (`make -n`): nothing is installed or simulated."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="needs GNU make")


def _dry_run(tmp_path: Path, out: Path, *extra: str) -> list[str]:
    venv = tmp_path / "venv"
    venv.mkdir(exist_ok=True)
    (venv / ".installed").touch()  # a venv newer than pyproject.toml: make does not rebuild it
    (venv / ".core-installed").touch()
    r = subprocess.run(
        ["make", "-n", "--no-print-directory", "reproduce", f"VENV={venv}", f"OUT={out}", *extra],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    return r.stdout.splitlines()


def _reproduce(lines: list[str]) -> str:
    (line,) = [ln for ln in lines if "coopmanip reproduce" in ln]
    return line


def test_a_second_make_reproduce_refreshes_what_the_first_wrote(tmp_path):
    out = tmp_path / "out" / "reproduce"
    lines = _dry_run(tmp_path, out)  # a fresh clone: no out/ yet
    assert f"mkdir -p {out.parent}/" in lines  # the lock and staging folder go into out/, not the root
    assert "--overwrite" in _reproduce(lines)  # nothing there to lose (and a killed run's staging is cleared)
    out.mkdir(parents=True)
    (out / "report.html").write_text("")
    (out / ".coopmanip-manifest.json").write_text(json.dumps({"files": ["report.html"]}))
    assert "--overwrite" in _reproduce(_dry_run(tmp_path, out))  # the manifest says what it wrote


def test_a_folder_of_yours_is_refused_unless_overwrite_1(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("")
    assert "--overwrite" not in _reproduce(_dry_run(tmp_path, out))
    assert "--overwrite" not in _reproduce(_dry_run(tmp_path, out, "OVERWRITE=0"))
    assert "--overwrite" in _reproduce(_dry_run(tmp_path, out, "OVERWRITE=1"))


def test_the_main_job_installs_only_its_tool_chain(tmp_path):
    """`make reproduce` runs the script's main set, which looks for the compiler tool-chain only;
    `make test` runs the test set (Chromium, Mesa EGL)."""
    assert "bash scripts/install-system-deps.sh main" in _dry_run(tmp_path, tmp_path / "o")
    r = subprocess.run(["bash", "scripts/install-system-deps.sh", "main"], cwd=ROOT, capture_output=True, text=True)
    said = r.stdout + r.stderr
    assert "g++" in said and "cmake" in said
    assert "chromium" not in said.lower() and "egl" not in said.lower() and "fonts" not in said
    r = subprocess.run(
        ["make", "-n", "--no-print-directory", "test", f"VENV={tmp_path / 'venv'}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert "bash scripts/install-system-deps.sh test" in r.stdout.splitlines()
