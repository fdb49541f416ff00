"""Output folders written all at once: a failed or interrupted command leaves nothing behind."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

__all__ = ["BadInput", "prepare_output", "commit_output", "discard_output"]


class BadInput(Exception):
    """A user error; the CLI prints it as one line and exits with status 2."""


def prepare_output(out: Path) -> Path:
    """A fresh staging folder for ``out``; refuses unwritable targets before any work.

    The staging folder sits inside ``out`` when it exists, else in the nearest
    existing ancestor, so that nothing (not even missing parents) is created
    under the final name until :func:`commit_output`.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BadInput(f"--out {out}: exists and is not a folder; give a folder path")
    anchor = out
    while not anchor.exists():
        anchor = anchor.parent
    if not anchor.is_dir() or not os.access(anchor, os.W_OK | os.X_OK):
        raise BadInput(f"--out {out}: {anchor} is not a writable folder; choose a folder you can write to")
    try:
        return Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=anchor))
    except OSError as e:
        raise BadInput(f"--out {out}: cannot create files there ({e.strerror}); choose a writable folder")


def commit_output(staging: Path, out: Path) -> None:
    """Move the staged files into ``out`` (the whole folder when ``out`` did not exist)."""
    out = Path(out)
    if out.is_dir():
        for p in staging.iterdir():
            target = out / p.name
            if target.is_dir():
                shutil.rmtree(target)
            os.replace(p, target)
        staging.rmdir()
    else:
        out.parent.mkdir(parents=True, exist_ok=True)
        os.replace(staging, out)


def discard_output(staging: Path | None) -> None:
    if staging is not None and staging.exists():
        shutil.rmtree(staging, ignore_errors=True)
