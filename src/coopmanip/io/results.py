"""The result of a run and its HDF5 file format (public; see docs/results.md).

Layout (T samples, N agents, SI units, world frame, twists and wrenches
``[linear; angular]``, quaternions ``[w, x, y, z]``)::

    /time                      (T,)      s
    /object/position           (T, 3)    m
    /object/quat_wxyz          (T, 4)
    /object/twist              (T, 6)    [m/s; rad/s]
    /desired/position, /desired/quat_wxyz, /desired/twist
    /agents/<i>/q, /dq         (T, n_i)  rad, rad/s
    /agents/<i>/tau_cmd        (T, n_i)  N m, commanded (before saturation)
    /agents/<i>/tau            (T, n_i)  N m, applied (saturated; zero after a failure)
    /agents/<i>/wrench         (T, 6)    the paper's f_i: wrench of agent i on the
                                         object, referred to the grasp point E_i
    /agents/<i>/controller/<name>  (T, ...) controller internals
    /internal_wrench           (T, 6N)   (I - G_M^+ G^T) f, the internal part of the
                                         stacked grasp wrenches for the run's distribution
    /constraint_residual       (T,)      worst grasp error max(|dp| [m], |dR| [rad])

Root attributes: ``scenario`` (the scenario file's text as given), ``coopmanip_version``,
``pin_version``, ``created`` (ISO 8601 UTC), ``status`` (``completed``,
``stopped`` or ``diverged``), ``events`` (JSON list of events). Each
``/agents/<i>`` has attributes ``robot``, ``ee_frame``, ``base_position``,
``base_quat_wxyz``, ``grasp_position``, ``grasp_quat_wxyz`` (the pose X_EO),
``torque_limit`` (the run's saturation) and ``urdf_effort_limit``.
Files are written to a temporary name in the same folder and renamed, so a
reader never sees a half-written file.
"""

from __future__ import annotations

import datetime as _dt
import errno
import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .memory import available_memory, gib
from .outputs import atomic_write

__all__ = [
    "Event",
    "AgentRecord",
    "SimulationResult",
    "COMPRESSION",
    "Compression",
    "ResultsFileError",
    "MAX_SAMPLES",
    "check_results_file",
]

#: The most samples a results file may declare: no run takes more steps
#: (:data:`~coopmanip.sim.budget.MAX_STEPS` is this number).
MAX_SAMPLES = 100_000_000
#: The 6-vectors and 3-/4-vectors of the layout: dataset -> its second dimension.
_WIDTHS = {
    "object/position": 3,
    "object/quat_wxyz": 4,
    "object/twist": 6,
    "desired/position": 3,
    "desired/quat_wxyz": 4,
    "desired/twist": 6,
}


class ResultsFileError(InputError):
    """A file that is not a readable coopmanip results file (foreign, corrupt, forged or too large
    to read); ``str(e)`` names the path, what is wrong and the fix."""


def _bad(path, why: str) -> ResultsFileError:
    return ResultsFileError(
        f"{path}: not a readable coopmanip results file: {why}; give a results.h5 written by coopmanip run"
    )


#: How :meth:`SimulationResult.save` compresses the arrays: an HDF5 filter and its option (the
#: gzip level), after the byte shuffle, one column per chunk. Measured on the reproduction's
#: runs (benchmarks/results_compression.py): gzip 1 keeps 0.55 (two WidowX, 70 s) to 0.76
#: (four UR5) of the uncompressed size, within 1 % of gzip 9, and writes the 19 MB four-UR5
#: adaptive run in 0.3 s (+0.28 s), read back in +0.05 s; lzf is 1.3x faster to write but 4-7 %
#: larger, and only h5py reads it, while gzip is a standard HDF5 filter (MATLAB, HDF5 tools).
Compression = tuple[str, int | None] | None
COMPRESSION: Compression = ("gzip", 1)


#: Samples per chunk along time (a chunk of 8-byte numbers: 512 kB, within h5py's 1 MB chunk cache).
CHUNK_SAMPLES = 65536


def _put(f, name: str, value, compression: Compression) -> None:
    """``f[name] = value`` with ``compression`` for a non-empty numeric array, chunked one column
    at a time along time (a column's successive samples share their high bytes, which the byte
    shuffle lines up: 0.61 of the size against 0.67 for h5py's automatic chunks on the adaptive
    estimates), byte-shuffled; scalars, empty arrays and text as they are (filters need chunks)."""
    a = np.asarray(value)
    if compression is None or a.ndim == 0 or a.size == 0 or a.dtype.kind not in "fiub":
        f[name] = a
        return
    kind, opts = compression
    chunks = (min(a.shape[0], CHUNK_SAMPLES),) + (1,) * (a.ndim - 1)
    f.create_dataset(name, data=a, chunks=chunks, compression=kind, compression_opts=opts, shuffle=True)


@dataclass(frozen=True)
class Event:
    """Something the run reports: a failure, a funnel left, drift, a NaN.

    ``kind`` is a short tag (``agent_failure``, ``controller_stop``,
    ``constraint_drift``, ``non_finite``, ...); ``agent`` is -1 when not tied
    to one agent; ``value`` the offending number when there is one (else None);
    ``quantity`` what it measures (e.g. ``e_s[yaw]`` for a funnel ratio).
    """

    time: float
    kind: str
    message: str
    agent: int = -1
    value: float | None = None
    quantity: str = ""

    def to_dict(self) -> dict:
        return {
            "time": self.time,
            "kind": self.kind,
            "message": self.message,
            "agent": self.agent,
            "value": self.value,
            "quantity": self.quantity,
        }

    @staticmethod
    def from_dict(d: dict) -> Event:
        return Event(d["time"], d["kind"], d["message"], d.get("agent", -1), d.get("value"), d.get("quantity", ""))


@dataclass
class AgentRecord:
    """Per-agent logs (T rows) and descriptive attributes."""

    q: np.ndarray
    dq: np.ndarray
    tau_cmd: np.ndarray
    tau: np.ndarray
    wrench: np.ndarray
    controller: dict[str, np.ndarray] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)


@dataclass
class SimulationResult:
    """One run: arrays in the HDF5 layout above, plus events and metadata."""

    time: np.ndarray
    object_position: np.ndarray
    object_quat_wxyz: np.ndarray
    object_twist: np.ndarray
    desired_position: np.ndarray
    desired_quat_wxyz: np.ndarray
    desired_twist: np.ndarray
    agents: list[AgentRecord]
    internal_wrench: np.ndarray
    constraint_residual: np.ndarray
    status: str = "completed"
    events: list[Event] = field(default_factory=list)
    scenario: str = ""
    attrs: dict[str, Any] = field(default_factory=dict)

    # --- persistence ---------------------------------------------------------

    def save(self, path: str | os.PathLike, compression: Compression = COMPRESSION) -> Path:
        """Write the HDF5 file atomically (:func:`~coopmanip.io.outputs.atomic_write`).

        ``compression``: the filter of every array dataset (:data:`COMPRESSION`, measured in
        ``benchmarks/results_compression.py``); ``None`` writes them contiguous. Readers need
        nothing: HDF5 undoes the filters (gzip is one of its standard filters, so MATLAB's
        ``h5read``, h5py or HDF5 itself read the file).
        The file is built in memory and written in one plain write (a full disk or ``ulimit -f``
        is then an :class:`OSError` naming ``path``, never a crash inside HDF5).
        """
        import pinocchio as pin

        from .. import __version__

        path = Path(path)
        with atomic_write(path) as tmp:
            with _hdf5_image(tmp, path) as f:

                def put(name: str, value) -> None:
                    _put(f, name, value, compression)

                f.attrs["scenario"] = self.scenario
                f.attrs["coopmanip_version"] = __version__
                f.attrs["pin_version"] = pin.__version__
                f.attrs["created"] = self.attrs.get("created", _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"))
                f.attrs["status"] = self.status
                f.attrs["events"] = json.dumps([e.to_dict() for e in self.events])
                for k, v in self.attrs.items():
                    if k not in ("created",):
                        f.attrs[k] = v
                for name, v in (
                    ("time", self.time),
                    ("object/position", self.object_position),
                    ("object/quat_wxyz", self.object_quat_wxyz),
                    ("object/twist", self.object_twist),
                    ("desired/position", self.desired_position),
                    ("desired/quat_wxyz", self.desired_quat_wxyz),
                    ("desired/twist", self.desired_twist),
                    ("internal_wrench", self.internal_wrench),
                    ("constraint_residual", self.constraint_residual),
                ):
                    put(name, v)
                for i, a in enumerate(self.agents):
                    g = f.create_group(f"agents/{i}")
                    for name in ("q", "dq", "tau_cmd", "tau", "wrench"):
                        put(f"agents/{i}/{name}", getattr(a, name))
                    for k, v in a.attrs.items():
                        g.attrs[k] = v
                    for k, v in a.controller.items():
                        put(f"agents/{i}/controller/{k}", v)
        return path

    @staticmethod
    def load(path: str | os.PathLike) -> SimulationResult:
        """Read a results file, checked first (:func:`check_results_file`: layout, shapes, declared
        size against the memory free): a foreign, corrupt or forged file is one
        :class:`ResultsFileError`, never a huge allocation."""
        import h5py

        try:
            with h5py.File(path, "r") as f:
                check_results_file(f, path)
                return SimulationResult._read(f)
        except ResultsFileError:
            raise
        except OSError as e:
            if e.errno in (errno.ENOENT, errno.EACCES, errno.EPERM, errno.EISDIR, errno.ENOTDIR):
                raise  # the environment's (a one-line fault in the CLI)
            raise _bad(
                path, f"HDF5 cannot read it ({str(e).splitlines()[0] if str(e) else type(e).__name__})"
            ) from None
        except (KeyError, ValueError, TypeError, IndexError, AttributeError) as e:
            raise _bad(path, f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else 'unreadable'}") from None

    @staticmethod
    def _read(f) -> SimulationResult:
        n = len(f["agents"]) if "agents" in f else 0
        agents = []
        for i in range(n):
            g = f[f"agents/{i}"]
            ctrl = {k: g[f"controller/{k}"][()] for k in g["controller"]} if "controller" in g else {}
            agents.append(
                AgentRecord(
                    g["q"][()],
                    g["dq"][()],
                    g["tau_cmd"][()],
                    g["tau"][()],
                    g["wrench"][()],
                    ctrl,
                    {k: _plain(v) for k, v in g.attrs.items()},
                )
            )
        reserved = {"scenario", "status", "events"}
        attrs = {k: _plain(v) for k, v in f.attrs.items() if k not in reserved}
        return SimulationResult(
            f["time"][()],
            f["object/position"][()],
            f["object/quat_wxyz"][()],
            f["object/twist"][()],
            f["desired/position"][()],
            f["desired/quat_wxyz"][()],
            f["desired/twist"][()],
            agents,
            f["internal_wrench"][()],
            f["constraint_residual"][()],
            str(f.attrs["status"]),
            [Event.from_dict(e) for e in json.loads(f.attrs["events"])],
            str(f.attrs["scenario"]),
            attrs,
        )

    # --- views ---------------------------------------------------------------

    @property
    def n_agents(self) -> int:
        return len(self.agents)

    def events_of(self, kind: str) -> list[Event]:
        return [e for e in self.events if e.kind == kind]


@contextmanager
def _hdf5_image(tmp: Path, path: Path) -> Iterator[Any]:
    """An ``h5py.File`` built in memory, written to ``tmp`` in one plain write when the block ends.

    HDF5 writing into a file on a full disk (or past ``ulimit -f``) fails in its own way and can
    crash the interpreter when the file is closed (seen: SIGSEGV in h5py's dealloc); a plain
    write raises :class:`OSError` naming ``path``, which the CLI reports in one line."""
    import io

    import h5py

    buf = io.BytesIO()
    with h5py.File(buf, "w") as f:
        yield f
    try:
        tmp.write_bytes(buf.getbuffer())
    except OSError as e:
        raise OSError(e.errno, e.strerror, str(path)) from None


def _shape(f, name: str) -> tuple[int, ...]:
    import h5py

    obj = f.get(name)
    if not isinstance(obj, h5py.Dataset):
        raise KeyError(f"no dataset /{name}")
    if obj.dtype.kind not in "fiu":
        raise TypeError(f"/{name} holds {obj.dtype}, not numbers")
    return tuple(int(n) for n in obj.shape)


def _declared_bytes(f) -> tuple[int, list[str]]:
    """Bytes of every dataset read whole, and the datasets whose stored data is smaller than
    they declare although they are not compressed (unwritten: a forged or truncated file)."""
    import h5py

    total, hollow = 0, []

    def visit(name, obj):
        nonlocal total
        if isinstance(obj, h5py.Dataset):
            n = int(np.prod(obj.shape, dtype=np.float64)) * obj.dtype.itemsize
            total += n
            if n > 4096 and not obj.compression and obj.id.get_storage_size() < n:
                hollow.append(f"/{name}")

    f.visititems(visit)
    return total, hollow


def check_results_file(f, path: str | os.PathLike = "") -> None:
    """Check an open results file (``h5py.File``) before it is read whole: the datasets of the
    layout (module docstring) with consistent shapes (T samples everywhere, the widths of each
    vector, ``6 N`` internal wrench columns), at most :data:`MAX_SAMPLES` samples, no dataset
    declaring more data than it stores (uncompressed), the total within the memory free, and the
    root attributes ``status`` and ``events`` (JSON). :class:`ResultsFileError` otherwise."""
    try:
        for key in ("status", "events", "scenario"):
            if key not in f.attrs:
                raise KeyError(f"no root attribute {key!r}")
        shape = _shape(f, "time")
        if len(shape) != 1:
            raise ValueError(f"/time has shape {shape}, not one column")
        T = shape[0]
        if T > MAX_SAMPLES:
            raise ValueError(f"it declares {T:.3g} samples, more than any run logs ({MAX_SAMPLES:.0e})")
        want = {name: (T, w) for name, w in _WIDTHS.items()} | {"constraint_residual": (T,)}
        names = sorted(f["agents"]) if "agents" in f else []
        n = len(names)
        if sorted(names) != sorted(str(i) for i in range(n)):
            raise ValueError(f"/agents holds {', '.join(names[:4])}, not the groups 0 .. {n - 1}")
        want["internal_wrench"] = (T, 6 * n)
        for i in range(n):
            nq = _shape(f, f"agents/{i}/q")
            nv = _shape(f, f"agents/{i}/dq")
            if len(nq) != 2 or len(nv) != 2:
                raise ValueError(f"/agents/{i}/q and dq must be (samples, joints)")
            want |= {f"agents/{i}/q": (T, nq[1])} | {f"agents/{i}/{k}": (T, nv[1]) for k in ("dq", "tau_cmd", "tau")}
            want[f"agents/{i}/wrench"] = (T, 6)
            for k in f[f"agents/{i}"].get("controller", {}):
                got = _shape(f, f"agents/{i}/controller/{k}")
                if not got or got[0] != T:
                    raise ValueError(f"/agents/{i}/controller/{k} has shape {got}, not {T} samples")
        for name, shape in want.items():
            got = _shape(f, name)
            if got != shape:
                raise ValueError(f"/{name} has shape {got}, expected {shape}")
        total, hollow = _declared_bytes(f)
        if hollow:
            raise ValueError(f"{', '.join(hollow[:3])} declare more data than the file stores (forged or truncated)")
        free = available_memory()
        if free is not None and total > free // 2:
            raise ValueError(f"reading it needs {gib(total)}, more than half the {gib(free)} of memory free")
        events = json.loads(_plain(f.attrs["events"]))
        if not isinstance(events, list) or not all(isinstance(e, dict) for e in events):
            raise ValueError("its events attribute is not a JSON list of events")
    except ResultsFileError:
        raise
    except json.JSONDecodeError as e:
        raise _bad(path, f"its events attribute is not JSON ({e})") from None
    except (KeyError, ValueError, TypeError) as e:
        raise _bad(path, str(e).strip("'\"")) from None


def _plain(v):
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v
