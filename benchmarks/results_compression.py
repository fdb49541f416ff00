"""Size and speed of results.h5 under each HDF5 compression: none, gzip 1 / 4 / 9, lzf (all shuffled).

Run: .venv/bin/python benchmarks/results_compression.py [RESULTS.h5 ...] [--repeat N]
(default: the results of out/reproduce/paper-sim-adaptive and paper-exp-adaptive, written by
``make reproduce``; any results.h5 of a real run works).

Each file is loaded once (``SimulationResult.load``) and written again with every setting
(``SimulationResult.save(path, compression=...)``, the code path ``coopmanip run`` uses), into a
temporary folder; the write and the read back (``SimulationResult.load``) are timed, best of
``--repeat`` (machines are noisy: the ratios in one run are what to read), and every array is
checked to come back bit for bit. Printed per setting: size (MB and relative to uncompressed),
write and read time (s and relative). Which setting ``save`` uses by default is
``coopmanip.io.results.COMPRESSION``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from coopmanip.io.results import Compression, SimulationResult

SETTINGS: dict[str, Compression] = {
    "none": None,
    "gzip 1": ("gzip", 1),
    "gzip 4": ("gzip", 4),
    "gzip 9": ("gzip", 9),
    "lzf": ("lzf", None),
}
DEFAULT = ["out/reproduce/paper-sim-adaptive/results.h5", "out/reproduce/paper-exp-adaptive/results.h5"]


def _arrays(r: SimulationResult) -> list[np.ndarray]:
    out = [
        r.time,
        r.object_position,
        r.object_quat_wxyz,
        r.object_twist,
        r.desired_position,
        r.desired_quat_wxyz,
        r.desired_twist,
        r.internal_wrench,
        r.constraint_residual,
    ]
    for a in r.agents:
        out += [a.q, a.dq, a.tau_cmd, a.tau, a.wrench, *(a.controller[k] for k in sorted(a.controller))]
    return out


def _best(f, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return min(times)


def measure(path: Path, repeat: int) -> None:
    r = SimulationResult.load(path)
    ref = _arrays(r)
    print(f"\n{path} ({path.stat().st_size / 1e6:.2f} MB on disk, {len(r.time)} samples, {r.n_agents} agents)")
    print(f"  {'setting':<8} {'size MB':>8} {'size':>6} {'write s':>8} {'write':>6} {'read s':>7} {'read':>6}")
    base: tuple[float, float, float] | None = None
    with tempfile.TemporaryDirectory() as tmp:
        for name, setting in SETTINGS.items():
            out = Path(tmp) / f"{name.replace(' ', '')}.h5"
            write = _best(lambda: r.save(out, compression=setting), repeat)
            read = _best(lambda: SimulationResult.load(out), repeat)
            back = _arrays(SimulationResult.load(out))
            assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(ref, back)), name
            size = out.stat().st_size / 1e6
            base = base or (size, write, read)
            print(
                f"  {name:<8} {size:8.2f} {size / base[0]:6.2f} {write:8.3f} {write / base[1]:6.2f} "
                f"{read:7.3f} {read / base[2]:6.2f}"
            )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("results", nargs="*", default=DEFAULT, help="results.h5 files of real runs")
    p.add_argument("--repeat", type=int, default=3, help="timings: best of this many (3)")
    args = p.parse_args()
    for f in args.results:
        measure(Path(f), args.repeat)


if __name__ == "__main__":
    main()
