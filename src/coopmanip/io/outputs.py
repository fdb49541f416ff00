"""Writing outputs so that a reader never sees half of them.

* :func:`atomic_write`: one file, written under a hidden temporary name beside
  it and renamed into place (results, figures, the report all go through it).
* :func:`prepare_output` / :func:`commit_output` / :func:`discard_output`: a
  whole output folder staged and moved in at once, so that a failed or
  interrupted command leaves nothing behind.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ..errors import InputError

__all__ = ["BadInput", "atomic_write", "prepare_output", "commit_output", "discard_output"]


class BadInput(InputError):
    """A bad output folder or command-line value (an :class:`~coopmanip.errors.InputError`)."""


@contextmanager
def atomic_write(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed to ``path``.

    The caller writes the whole file to the yielded path (any writer: h5py,
    matplotlib, ``open``). On an exception the temporary file is removed and
    ``path`` is untouched; ``os.replace`` makes the switch atomic on one
    filesystem, which the hidden name in the same folder guarantees.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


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
        raise BadInput(f"--out {out}: cannot create files there ({e.strerror}); choose a writable folder") from None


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
