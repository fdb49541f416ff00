"""Agent bundle files: one agent's compiled law in a directory, for C++ loops without Python.

:class:`BundleWriter` and :func:`write_bundle` write the files that
``coopmanip::loadAgentBundle(directory)`` reads (``core/include/coopmanip/agent_bundle.hpp``
documents the format), every number with ``repr`` (exact round trip);
``coopmanip.sim.compiled.export_agent_bundle`` fills them from a Python controller.
:func:`read_agent_arrays` parses an ``agent.txt`` (for inspection and tests);
:func:`example_program` gives the path of a compiled example installed with the package
(``realtime_agent``: a bundle stepped at 1 kHz on recorded readings, see
``core/examples/realtime_agent.cpp``).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

__all__ = ["BUNDLE_FORMAT", "BundleWriter", "example_program", "read_agent_arrays", "write_bundle"]

#: The version of the format written (agent_bundle.hpp reads this one only).
BUNDLE_FORMAT = 2

def _num(x) -> str:
    """Exact decimal form of a double: integers as such (not -0.0), else ``repr`` (the
    shortest round-trip form; 'inf', '-inf', 'nan' as std::from_chars reads them)."""
    x = float(x)
    if x.is_integer() and abs(x) < 2.0**53 and not (x == 0.0 and math.copysign(1.0, x) < 0):
        return str(int(x))
    return repr(x)


class BundleWriter:
    """The fields of an ``agent.txt``, in order (format: core/include/coopmanip/agent_bundle.hpp);
    a name written twice is a bug (AssertionError)."""

    def __init__(self):
        self.lines: list[str] = []
        self.names: set[str] = set()

    def _name(self, name: str) -> None:
        if name in self.names:
            raise AssertionError(f"bundle field {name!r} written twice")
        self.names.add(name)

    def array(self, name: str, a, shape: tuple[int, int] | None = None) -> None:
        """``a`` as rows x cols (1-D: 1 x n unless ``shape`` says otherwise)."""
        self._name(name)
        a = np.asarray(a, dtype=float)
        if shape is None:
            shape = (1, a.size) if a.ndim <= 1 else (a.shape[0], int(np.prod(a.shape[1:])))
        rows, cols = shape
        if rows * cols != a.size:
            raise AssertionError(f"bundle field {name!r}: {a.shape} is not {rows}x{cols}")
        flat = a.reshape(-1)
        self.lines.append(" ".join([name, str(rows), str(cols), *(_num(v) for v in flat)]))

    def scalar(self, name: str, x) -> None:
        self.array(name, [x], (1, 1))

    def text(self, name: str, *words: str) -> None:
        self._name(name)
        for w in words:
            if not w or any(c.isspace() for c in w):
                raise ValueError(f"bundle field {name!r}: {w!r} is not one word (no blanks)")
        self.lines.append(" ".join([name, "text", *words]))


def write_bundle(directory, model_text: str, writer: BundleWriter, header: str) -> Path:
    """Write a bundle into ``directory`` (created; files replaced, each atomically): ``model.txt``
    (``pinocchio.Model.saveToString()`` text) and ``agent.txt`` (``header`` lines, each starting
    with ``#``, then the writer's fields). Returns the directory as a ``Path``."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    _write(out / "model.txt", model_text)
    _write(out / "agent.txt", header + "\n".join(writer.lines) + "\n")
    return out


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="ascii", newline="") as f:
        f.write(text)
    os.replace(tmp, path)


def read_agent_arrays(path) -> dict:
    """The fields of an ``agent.txt`` (or a bundle directory): numeric ones as 2-D float
    arrays (rows x cols), text ones as lists of words. Minimal checks (the C++ reader is
    the strict one)."""
    path = Path(path)
    if path.is_dir():
        path = path / "agent.txt"
    out: dict = {}
    for line in path.read_text(encoding="ascii").splitlines():
        words = line.split()
        if not words or words[0].startswith("#"):
            continue
        name = words[0]
        if len(words) >= 2 and words[1] == "text":
            out[name] = words[2:]
        else:
            rows, cols = int(words[1]), int(words[2])
            out[name] = np.array([float(v) for v in words[3:]], dtype=float).reshape(rows, cols)
    return out


def example_program(name: str) -> str:
    """The path of an example program installed with coopmanip_core (``"realtime_agent"``).

    Raises ``FileNotFoundError`` when this installation has no such program.
    """
    if os.sep in name or (os.altsep and os.altsep in name) or name in ("", ".", ".."):
        raise ValueError(f"example_program: {name!r} is a program name, not a path")
    path = Path(__file__).resolve().parent / "bin" / name
    if not path.is_file():
        raise FileNotFoundError(
            f"coopmanip_core has no example program {name!r} (looked for {path}); rebuild the core (make core)"
        )
    return str(path)
