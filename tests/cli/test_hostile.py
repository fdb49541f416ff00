"""Every path inside its folder (issue 23, item 2): hostile names walked through every verb that
writes (run, plot, animate, export-mjcf, compare, sweep, tune), names with control characters
refused, and --overwrite replacing only what coopmanip wrote (export-mjcf's mesh folder)."""

import json
import os
from pathlib import Path

import pytest

from coopmanip.cli import main
from coopmanip.io.outputs import MANIFEST, inside, safe_name


def run_cli(capsys, *args):
    code = main(list(args))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _tree(root: Path) -> set[str]:
    return {p.relative_to(root).as_posix() for p in root.rglob("*")}


@pytest.mark.parametrize(
    "name, expected",
    [
        ("../../escaped", "escaped"),
        ("/tmp/abs/x", "tmp_abs_x"),
        ("a/b/../c", "a_b_.._c"),
        ("..", "run"),
        (".hidden", "hidden"),
        ("-rf", "rf"),
        ("a\x00b\nc", "a_b_c"),
        ("名前 ☃", "名前__"),
        ("", "run"),
    ],
)
def test_safe_name_keeps_a_name_inside_one_folder(name, expected, tmp_path):
    s = safe_name(name)
    assert s == expected
    assert "/" not in s and "\x00" not in s and not s.startswith((".", "-"))
    assert inside(tmp_path, f"{s}_pose.png").parent == tmp_path.resolve()
    long = safe_name("é" * 300)
    assert len(long.encode()) <= 64 and long == "é" * 32


def test_inside_refuses_a_path_that_leaves_its_folder(tmp_path):
    with pytest.raises(ValueError, match="outside"):
        inside(tmp_path / "a", "../b.png")
    with pytest.raises(ValueError, match="outside"):
        inside(tmp_path / "a", "/etc/passwd")


@pytest.fixture(params=["../../escaped", "ABSOLUTE"])
def hostile(request, base_text, tmp_path):
    """A scenario named to escape: two levels up, or an absolute path (a folder beside tmp_path)."""
    name = str(tmp_path.parent / f"{tmp_path.name}-escaped") if request.param == "ABSOLUTE" else request.param
    work = tmp_path / "a" / "b"  # ../../ from here is tmp_path itself
    work.mkdir(parents=True)
    path = work / "s.toml"
    path.write_text(base_text.replace('name = "tiny"', f"name = {json.dumps(name)}"))
    return path, name


@pytest.mark.slow  # 5-11 s: a run with figures, a plot, an animation and an export
def test_a_hostile_name_writes_only_inside_the_outputs_of_every_verb(hostile, tmp_path, capsys, monkeypatch):
    path, name = hostile
    work = path.parent
    monkeypatch.chdir(work)
    outside_before = set(os.listdir(tmp_path.parent))
    code, _, err = run_cli(capsys, "check", str(path))
    assert code == 0, err
    assert run_cli(capsys, "run", str(path), "--out", "o")[0] == 0
    figures = sorted(p.name for p in (work / "o" / "figures").iterdir())
    stem = safe_name(name)  # "escaped", or the absolute path's 64 first bytes with / made _
    assert figures and all(f.startswith(f"{stem}_") for f in figures) and "/" not in stem, figures
    assert run_cli(capsys, "plot", "o/results.h5", "--out", "o/plots")[0] == 0
    code, _, err = run_cli(capsys, "animate", "o/results.h5", "-o", "o/a.gif", "--size", "64x48", "--fps", "5")
    assert code == 0, err
    assert run_cli(capsys, "export-mjcf", str(path), "-o", "o/x.xml")[0] == 0
    # every file is in the outputs named on the command line, listed by their manifests
    written = _tree(work) - {"s.toml"}
    assert all(w == "o" or w.startswith("o/") for w in written), written
    listed = set(json.loads((work / "o" / MANIFEST).read_text())["files"])
    assert {f"figures/{f}" for f in figures} <= listed
    assert _tree(tmp_path) == {"a", "a/b"} | {f"a/b/{w}" for w in _tree(work)}  # nothing two levels up
    assert set(os.listdir(tmp_path.parent)) == outside_before  # nor beside it (the absolute name)
    assert not Path(name).exists() or name.startswith("..")


@pytest.mark.parametrize("bad", ["a\x00b", "line\nbreak", "tab\there", "\u202eevil"])
def test_a_name_with_control_characters_is_refused_by_check_and_run(bad, base_text, write, tmp_path, capsys):
    path = write(base_text.replace('name = "tiny"', f"name = {json.dumps(bad)}"))
    for verb in (["check", str(path)], ["run", str(path), "--out", str(tmp_path / "o")]):
        code, _, err = run_cli(capsys, *verb)
        assert code == 2 and "name: contains control characters" in err and err.count("\n") == 1, err
    assert not (tmp_path / "o").exists()


def test_export_overwrite_replaces_only_the_meshes_it_wrote(tmp_path, capsys):
    xml = tmp_path / "mine.xml"
    assert run_cli(capsys, "export-mjcf", "paper-sim-adaptive", "-o", str(xml))[0] == 0
    assets = tmp_path / "mine_assets"
    meshes = sorted(p.name for p in assets.glob("*.stl"))
    (assets / "notes.txt").write_text("my notes")
    (assets / meshes[0]).write_bytes(b"changed")  # one of coopmanip's, changed since
    code, _, err = run_cli(capsys, "export-mjcf", "paper-sim-adaptive", "-o", str(xml))
    assert code == 2 and "--overwrite" in err and (assets / meshes[0]).read_bytes() == b"changed"
    assert run_cli(capsys, "export-mjcf", "paper-sim-adaptive", "-o", str(xml), "--overwrite")[0] == 0
    assert (assets / "notes.txt").read_text() == "my notes"  # the user's file is kept
    assert (assets / meshes[0]).read_bytes() != b"changed"  # coopmanip's is rewritten
    assert sorted(json.loads((assets / MANIFEST).read_text())["files"]) == meshes
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine.xml", "mine_assets"]  # no staging left


@pytest.mark.parametrize("verb", ["animate", "export-mjcf"])
def test_a_single_file_output_is_checked_before_any_work(verb, tmp_path, capsys, monkeypatch):
    """-o naming a folder, a missing folder or /proc: one line, exit 2, before rendering or building."""
    import coopmanip.app.visualize as vis

    def no_work(*a, **k):
        raise AssertionError("the output was checked too late")

    monkeypatch.setattr(vis, "load_results", no_work)
    monkeypatch.setattr(vis, "build_run", no_work)
    what = ["animate", str(tmp_path / "r.h5")] if verb == "animate" else ["export-mjcf", "paper-exp-adaptive"]
    suffix = ".gif" if verb == "animate" else ".xml"
    (tmp_path / "folder").mkdir()
    for target, words in [
        (tmp_path / "folder", "is a folder"),
        (tmp_path / "nowhere" / f"x{suffix}", "does not exist"),
        (Path("/proc") / f"x{suffix}", "cannot create files in /proc"),
    ]:
        code, _, err = run_cli(capsys, *what, "-o", str(target))
        assert code == 2 and words in err and err.count("\n") == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder"]


@pytest.mark.slow  # two Dask clusters and both engines: ~15 s
def test_sweep_tune_and_compare_with_hostile_names_write_inside_their_outputs(tmp_path, capsys, monkeypatch):
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    from coopmanip.app.scenario import scenario_text

    text, _ = scenario_text("paper-exp-adaptive")  # a controller with gains to tune
    assert text.count('name = "paper-exp-adaptive"') == 1
    (work / "s.toml").write_text(text.replace('name = "paper-exp-adaptive"', 'name = "../../escaped"'))
    (work / "sw.toml").write_text(
        'name = "../../../sweep\\u0020x"\nscenario = "s.toml"\nduration = 0.1\n[[parameters]]\npath = "object.mass"\n'
        "values = [0.05, 0.06]\n"
    )
    code, _, err = run_cli(capsys, "sweep", "sw.toml", "--out", "sw", "--workers", "1")
    assert code == 0, err
    args = ["tune", "s.toml", "--out", "t.toml", "--trials", "1", "--duration", "0.1", "--workers", "1"]
    code, _, err = run_cli(capsys, *args, "--no-verify")
    assert code in (0, 1), err  # tuned or no feasible candidate: either way inside its outputs
    code, _, err = run_cli(capsys, "compare", "s.toml", "--out", "cmp", "--duration", "0.05")
    assert code == 0, err
    tops = {w.split("/")[0] for w in _tree(work)}
    assert tops <= {"s.toml", "sw.toml", "sw", "t.toml", "t-evidence", "cmp"}, tops
    assert _tree(tmp_path) == {"a", "a/b"} | {f"a/b/{w}" for w in _tree(work)}  # nothing above
