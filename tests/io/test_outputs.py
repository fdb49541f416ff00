"""Output folders (io.outputs): staged whole, refused when they hold files, --overwrite replaces only
what coopmanip wrote (its manifest), one writer at a time (flock), stale staging folders named and cleaned."""

import json
import os
import subprocess
import sys

import pytest

from coopmanip.io.outputs import (
    MANIFEST,
    BadInput,
    BusyOutput,
    clean_output,
    commit_output,
    discard_output,
    prepare_output,
    stale_partials,
)


def write_run(out, files, overwrite=False):
    """One command writing ``files`` ({relative path: text}) into ``out``."""
    st = prepare_output(out, overwrite=overwrite)
    for rel, text in files.items():
        p = st.path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    commit_output(st)
    return st


def tree(root):
    return {p.relative_to(root).as_posix(): p.read_text() for p in sorted(root.rglob("*")) if p.is_file()}


def dead_pid():
    p = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    return int(p.stdout)


def test_new_folder_is_moved_in_whole_with_its_manifest(tmp_path):
    out = tmp_path / "a" / "b" / "run"
    write_run(out, {"results.h5": "r1", "figures/pose.png": "p1"})
    assert tree(out) == {"results.h5": "r1", "figures/pose.png": "p1", MANIFEST: tree(out)[MANIFEST]}
    assert json.loads((out / MANIFEST).read_text())["files"] == ["figures/pose.png", "results.h5"]
    # nothing else is left: no lock file, no staging folder, at any level
    assert sorted(p.name for p in tmp_path.rglob("*")) == sorted(
        ["a", "b", "run", "figures", "pose.png", "results.h5", MANIFEST]
    )


def test_a_folder_that_holds_files_is_refused_without_overwrite(tmp_path):
    out = tmp_path / "run"
    write_run(out, {"results.h5": "r1"})
    with pytest.raises(BadInput, match="--overwrite") as e:
        prepare_output(out)
    assert "results.h5" in str(e.value) and "\n" not in str(e.value)
    assert tree(out)["results.h5"] == "r1" and not [p for p in tmp_path.rglob(".*partial*")]
    # an existing empty folder is fine
    (tmp_path / "empty").mkdir()
    write_run(tmp_path / "empty", {"results.h5": "r"})
    assert (tmp_path / "empty" / "results.h5").read_text() == "r"


def test_overwrite_replaces_only_what_coopmanip_wrote(tmp_path):
    out = tmp_path / "run"
    write_run(out, {"results.h5": "r1", "figures/pose.png": "p1", "figures/old.png": "o1"})
    (out / "figures" / "mine.png").write_text("user")  # the user's own files
    (out / "notes.txt").write_text("user notes")
    st = write_run(out, {"results.h5": "r2", "figures/pose.png": "p2"}, overwrite=True)
    t = tree(out)
    assert t["results.h5"] == "r2" and t["figures/pose.png"] == "p2"
    assert "figures/old.png" not in t  # written by the earlier run, not by this one: removed
    assert t["figures/mine.png"] == "user" and t["notes.txt"] == "user notes"
    assert json.loads(t[MANIFEST])["files"] == ["figures/pose.png", "results.h5"]
    assert st.replaced_foreign == []
    # a run without figures removes the earlier figures but keeps the user's file and its folder
    write_run(out, {"results.h5": "r3"}, overwrite=True)
    assert sorted(tree(out)) == [MANIFEST, "figures/mine.png", "notes.txt", "results.h5"]


def test_a_manifest_cannot_point_outside_the_folder(tmp_path):
    out = tmp_path / "run"
    write_run(out, {"results.h5": "r1"})
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    (out / MANIFEST).write_text(json.dumps({"files": ["../victim.txt", str(victim), "results.h5"]}))
    write_run(out, {"metrics.json": "m"}, overwrite=True)
    assert victim.read_text() == "keep" and not (out / "results.h5").exists()


def test_a_second_writer_is_refused_at_once_and_the_first_is_intact(tmp_path):
    out = tmp_path / "run"
    first = prepare_output(out)
    (first.path / "results.h5").write_text("first")
    with pytest.raises(BusyOutput, match=f"pid {os.getpid()}"):
        prepare_output(out, overwrite=True)
    with pytest.raises(BusyOutput):
        clean_output(out)
    commit_output(first)
    assert tree(out)["results.h5"] == "first"
    write_run(out, {"results.h5": "second"}, overwrite=True)  # the lock is free again
    assert tree(out)["results.h5"] == "second"


def test_the_lock_is_held_across_processes(tmp_path):
    out = tmp_path / "run"
    st = prepare_output(out)
    code = f"from coopmanip.io.outputs import prepare_output; prepare_output({str(out)!r})"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode != 0 and "BusyOutput" in p.stderr and "another coopmanip command" in p.stderr
    discard_output(st)
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr  # released by discard (and by the child's death: no leftover)


def test_stale_staging_folders_are_named_and_cleaned(tmp_path):
    out = tmp_path / "run"
    stale = tmp_path / f".run.partial-{dead_pid()}-abcd1234"
    stale.mkdir()
    (stale / "results.h5").write_text("half")
    live = tmp_path / f".run.partial-{os.getpid()}-live0000"  # a running process's: not stale
    live.mkdir()
    other = tmp_path / f".other.partial-{dead_pid()}-x"  # another folder's
    other.mkdir()
    assert stale_partials(out) == [stale]
    write_run(out, {"results.h5": "r"})
    assert stale_partials(out) == [stale]  # still found beside the folder once it exists
    inside = out / f".run.partial-{dead_pid()}-in"  # a killed --overwrite run stages inside
    inside.mkdir()
    assert stale_partials(out) == sorted([stale, inside])
    assert clean_output(out) == sorted([stale, inside])
    assert not stale.exists() and not inside.exists() and live.exists() and other.exists()
    assert tree(out)["results.h5"] == "r"
    # --overwrite removes them too
    stale.mkdir()
    st = prepare_output(out, overwrite=True)
    assert st.stale == [stale] and not stale.exists()
    discard_output(st)
    assert clean_output(tmp_path / "never") == []


def test_bad_targets(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(BadInput, match="not a folder"):
        prepare_output(f)
    with pytest.raises(BadInput, match="--out .*not a writable folder"):
        prepare_output(f / "sub")
