"""Environment faults are not bugs (issue 23, item 5): a full disk, a file-size limit, a read-only
or unwritable folder give one line naming the path and the cause (exit 2), with the previous
results intact; foreign, corrupt or forged results files are refused before they are read whole.

The disk is filled three ways: ``RLIMIT_FSIZE`` in a subprocess (any user), fault injection of
``ENOSPC`` into the writes, and a real 300 kB tmpfs when the tests run as root."""

import errno
import hashlib
import json
import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from coopmanip.cli import main
from coopmanip.io.outputs import ENVIRONMENT_ERRNOS, environment_fault
from coopmanip.io.results import ResultsFileError, SimulationResult

CLI = [sys.executable, "-m", "coopmanip.cli"]


def run_cli(capsys, *args):
    code = main(list(args))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.iterdir() if p.is_file()}


def _error_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("coopmanip: error:")]


# --- the message ------------------------------------------------------------------------------


@pytest.mark.parametrize("code", sorted(ENVIRONMENT_ERRNOS))
def test_each_environment_fault_is_one_line_with_the_path_the_cause_and_the_fix(code):
    msg = environment_fault(OSError(code, os.strerror(code), "/data/out/results.h5"))
    assert msg == f"/data/out/results.h5: {os.strerror(code)} ({errno.errorcode[code]}); {ENVIRONMENT_ERRNOS[code]}"
    assert "\n" not in msg


def test_faults_whose_errno_is_only_in_the_text_and_staged_names_read_as_the_users_paths():
    # h5py and pyarrow put the errno in their message only
    h5 = OSError(
        "Unable to create file (unable to open file: name = '/d/.o.partial-12-0badf00d/results.h5', errno = 28)"
    )
    assert environment_fault(h5).startswith("/d/o/results.h5: No space left on device (ENOSPC)")
    arrow = OSError("Error writing bytes to file. Detail: [errno 28] No space left on device")
    assert environment_fault(arrow).startswith("No space left on device (ENOSPC)")
    staged = OSError(errno.EFBIG, "File too large", "/d/o/.o.partial-7-12345678/figures/.x_pose.png.7.abcdef12.tmp")
    assert environment_fault(staged).startswith("/d/o/figures/x_pose.png: File too large (EFBIG)")
    assert environment_fault(OSError(errno.ECONNRESET, "reset")) is None  # not the environment's: a bug
    assert environment_fault(ValueError("x")) is None


# --- a full disk --------------------------------------------------------------------------------


def _limited(args, cwd, limit=20_000):
    """The CLI in a subprocess that may write files of at most ``limit`` bytes (``ulimit -f``)."""

    def lim():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))

    return subprocess.run([*CLI, *args], preexec_fn=lim, capture_output=True, text=True, timeout=120, cwd=cwd)


def test_a_file_size_limit_is_one_line_and_the_previous_run_stays_intact(base_text, write, tmp_path):
    path = write(base_text)
    p = _limited(["run", str(path), "--out", "new"], tmp_path)
    assert len(_error_lines(p.stderr)) == 1, (p.returncode, p.stderr[-3000:])
    (line,) = _error_lines(p.stderr)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr[-2000:]
    assert f"{tmp_path}/new/results.h5: File too large (EFBIG)" in line
    assert sorted(q.name for q in tmp_path.iterdir()) == ["s.toml"]  # no folder, staging or lock left
    assert main(["run", str(path), "--out", str(tmp_path / "old"), "--no-figures"]) == 0
    before = _digest(tmp_path / "old")
    p = _limited(["run", str(path), "--out", "old", "--overwrite"], tmp_path)
    assert p.returncode == 2 and len(_error_lines(p.stderr)) == 1 and "EFBIG" in p.stderr, p.stderr[-2000:]
    assert _digest(tmp_path / "old") == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ["old", "s.toml"]


def test_enospc_injected_into_a_run_is_one_line_naming_the_file(base_text, write, tmp_path, capsys, monkeypatch):
    path = write(base_text)
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--no-figures"]) == 0
    capsys.readouterr()
    before = _digest(tmp_path / "o")
    real = Path.write_bytes

    def full(self, data):
        if self.name.endswith(".tmp"):  # the results file's image, written under its temporary name
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, data)

    monkeypatch.setattr(Path, "write_bytes", full)
    code, _, err = run_cli(capsys, "run", str(path), "--out", str(tmp_path / "o"), "--overwrite", "--no-figures")
    assert code == 2 and _error_lines(err) == [
        f"coopmanip: error: {tmp_path}/o/results.h5: No space left on device (ENOSPC); free some space or write elsewhere"
    ]
    assert _digest(tmp_path / "o") == before and not [q for q in tmp_path.rglob("*") if ".partial-" in q.name]


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which("mount") is None, reason="needs root to mount a tmpfs")
def test_a_real_full_disk_and_a_read_only_folder(base_text, write, tmp_path, capsys):
    path = write(base_text)
    disk, ro = tmp_path / "disk", tmp_path / "ro"
    disk.mkdir()
    ro.mkdir()
    for target, opts in ((disk, "size=300k"), (ro, "size=64k,ro")):
        if subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(target)], capture_output=True).returncode:
            pytest.skip("mount is not permitted here")
    try:
        assert main(["run", str(path), "--out", str(disk / "o"), "--no-figures"]) == 0
        before = _digest(disk / "o")
        code, _, err = run_cli(capsys, "run", str(path), "--out", str(disk / "o"), "--overwrite")  # figures: too big
        (line,) = _error_lines(err)
        assert code == 2 and "No space left on device (ENOSPC)" in line and str(disk / "o") in line
        assert _digest(disk / "o") == before and sorted(q.name for q in disk.iterdir()) == ["o"]
        for args in (
            ["export-mjcf", "paper-exp-adaptive", "-o", str(ro / "x.xml")],
            ["run", str(path), "--out", str(ro / "o")],
        ):
            code, _, err = run_cli(capsys, *args)
            (line,) = _error_lines(err)
            assert code == 2 and "read-only" in line.lower() and str(ro) in line, err
    finally:
        for target in (disk, ro):
            subprocess.run(["umount", str(target)], capture_output=True)


def test_a_folder_that_cannot_take_a_file_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    """EROFS / EACCES injected where coopmanip first creates a file there (the lock): one line."""
    import coopmanip.io.outputs as outputs

    real = os.open

    def refuse(path, flags, *a, **k):
        if str(path).endswith(".lock"):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), path)
        return real(path, flags, *a, **k)

    monkeypatch.setattr(outputs.os, "open", refuse)
    code, _, err = run_cli(capsys, "export-mjcf", "paper-exp-adaptive", "-o", str(tmp_path / "x.xml"))
    assert code == 2 and _error_lines(err) == [
        f"coopmanip: error: -o {tmp_path / 'x.xml'}: cannot create files in {tmp_path} (Read-only file system); "
        "choose a writable folder"
    ]
    assert list(tmp_path.iterdir()) == []


# --- foreign, corrupt and forged results files -------------------------------------------------------


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """A real results.h5 (0.05 s of the tiny scenario) to corrupt."""
    from coopmanip.app.run import run
    from coopmanip.app.scenario import parse_scenario

    here = Path(__file__).with_name("conftest.py")
    base = {}
    exec(compile(here.read_text(), str(here), "exec"), base)  # the BASE scenario of conftest.py
    out = tmp_path_factory.mktemp("res") / "run"
    run(parse_scenario(base["BASE"]), out, text=base["BASE"], figures=False)
    return out / "results.h5"


def _forged(src: Path, dst: Path, T: int) -> None:
    """``dst``: the layout of ``src`` declaring ``T`` samples, chunked, no chunk written (tiny)."""
    with h5py.File(src, "r") as g, h5py.File(dst, "w") as f:
        for k, v in g.attrs.items():
            f.attrs[k] = v

        def copy(name, obj):
            if isinstance(obj, h5py.Dataset):
                shape = (T, *obj.shape[1:])
                f.create_dataset(name, shape=shape, dtype=obj.dtype, chunks=(4096, *obj.shape[1:]))

        g.visititems(copy)


CORRUPT = {
    "not HDF5": (lambda p: p.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(range(256)) * 40), "HDF5 cannot read it"),
    "events not JSON": (lambda p: h5py.File(p, "r+").attrs.__setitem__("events", "not json {"), "not JSON"),
    "position with 2 columns": (None, "/object/position has shape"),
    "2e9 samples declared": ("forge:2000000000", "more than any run logs"),
    "datasets declaring more than they hold": ("forge:50000000", "declare more data than the file stores"),
}


@pytest.mark.parametrize("case", list(CORRUPT))
def test_a_corrupt_or_forged_results_file_is_one_line_for_plot_and_animate(case, results, tmp_path, capsys):
    how, words = CORRUPT[case]
    bad = tmp_path / "bad.h5"
    if isinstance(how, str):
        _forged(results, bad, int(how.split(":")[1]))
        assert bad.stat().st_size < 1e6  # a small file declaring gigabytes
    else:
        shutil.copy(results, bad)
        if how is None:
            with h5py.File(bad, "r+") as f:
                pos = f["object/position"][()]
                del f["object/position"]
                f["object/position"] = pos[:, :2]
        else:
            how(bad)
            if case == "events not JSON":
                h5py.File(bad, "r").close()
    with pytest.raises(ResultsFileError, match=words):
        SimulationResult.load(bad)
    for args in (
        ["plot", str(bad), "--out", str(tmp_path / "p")],
        ["animate", str(bad), "-o", str(tmp_path / "a.gif")],
    ):
        code, _, err = run_cli(capsys, *args)
        assert code == 2 and err.count("\n") == 1 and words in err and str(bad) in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.h5"]


def test_a_results_file_round_trips_through_the_checks(results):
    r = SimulationResult.load(results)
    assert r.status == "completed" and len(r.time) == r.object_position.shape[0] > 0
    with h5py.File(results, "r") as f:
        assert json.loads(f.attrs["events"]) == [e.to_dict() for e in r.events]
    assert np.all(np.isfinite(r.internal_wrench))


@pytest.mark.slow  # a 2-worker Dask cluster in a subprocess: 5-8 s
def test_a_sweep_on_a_full_disk_is_one_line_and_keeps_its_rows(tmp_path):
    sweep = tmp_path / "sw.toml"
    sweep.write_text(
        'name = "m"\nscenario = "paper-exp-adaptive"\nduration = 0.2\n[[parameters]]\npath = "object.mass"\n'
        "values = [0.05, 0.06]\n"
    )
    p = _limited(["sweep", str(sweep), "--out", "s"], tmp_path)  # rows fit in 20 kB, the summary page does not
    (line,) = _error_lines(p.stderr)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr[-2000:]
    assert line.startswith("coopmanip: error: s/summary.html: File too large (EFBIG)")  # the path as given
    from coopmanip.app.sweep import read_runs

    assert sorted(read_runs(tmp_path / "s")["param:object.mass"]) == [0.05, 0.06]
    assert not list(tmp_path.glob(".s.*")) and not list((tmp_path / "s").glob(".s.lock"))  # the locks are gone
