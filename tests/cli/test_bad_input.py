"""Bad input: one line naming the field and the fix, exit status 2, no traceback, nothing left behind."""

import os
import subprocess
import sys

import pytest

from coopmanip.app.scenario import scenario_text
from coopmanip.cli import main


def run_cli(capsys, *args):
    code = main(list(args))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


CASES = {
    "malformed": (lambda t: t.replace('kind = "constant"', 'kind = "constant'), "malformed TOML"),
    "unknown key": (lambda t: t.replace("mass = 0.062", "mass = 0.062\ncolour = 'red'"), "object.colour"),
    # a field of another law names that law (e.g. the authors' clip under the printed PPC)
    "field of another law": (
        lambda t: t.replace('kind = "gravity_compensation"', 'kind = "gravity_compensation"\nK = [1.0, 1.0]'),
        'controller.K: K is a field of kind = "impedance": use that kind',
    ),
    "wrong type": (lambda t: t.replace("duration = 0.05", 'duration = "long"'), "simulation.duration"),
    "nan mass": (lambda t: t.replace("mass = 0.062", "mass = nan"), "object.mass"),
    "negative mass": (lambda t: t.replace("mass = 0.062", "mass = -1.0"), "object.mass"),
    "unknown robot": (lambda t: t.replace('robot = "planar_widowx"', 'robot = "widowz"', 1), "arms[0].robot"),
    "unreachable grasp": (
        lambda t: t.replace("base = { position = [0.603, 0.0, 0.0]", "base = { position = [3.0, 0.0, 0.0]"),
        "cannot reach",
    ),
    "centroid": (lambda t: t.replace("m_star = [1.0, 1.0]", "m_star = [1.0, 3.0]"), "centroid"),
    "funnel": (
        lambda t: (
            t.replace(
                '[controller]\nkind = "gravity_compensation"',
                '[controller]\nkind = "ppc"\ng_s = 0.05\ng_v = 10.0\n'
                "funnels_s = { value = 0.03, decay = 0.2, rho_inf = 0.02 }\n"
                "funnels_v = { value = 5.0, decay = 0.2, rho_inf = 5.0 }",
            )
            + "\n[initial]\nposition = [0.3, 0.0, 0.15]\n"
        ),
        "funnel",
    ),
    "singularity": (
        lambda t: t.replace(
            'kind = "constant"\nposition = [0.3, 0.0, 0.10]\nrpy = [0.0, 0.0, 0.0]',
            'kind = "waypoints"\ntimes = [0.0, 0.04]\n'
            "positions = [[0.3, 0.0, 0.10], [0.3, 0.0, 0.281]]\n"
            "rpy = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]",
        ),
        "singularity",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_scenario_is_one_line_and_exit_2(case, base_text, write, tmp_path, capsys):
    mutate, needle = CASES[case]
    bad = mutate(base_text)
    assert bad != base_text, "the mutation must change the scenario"
    path = write(bad)
    out = tmp_path / "out"
    code, stdout, err = run_cli(capsys, "run", str(path), "--out", str(out))
    assert code == 2
    lines = [l for l in err.strip().splitlines() if l.startswith("coopmanip: error:")]
    assert len(lines) == 1, err
    assert needle in lines[0], lines[0]
    assert "Traceback" not in err
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] == ["s.toml"]
    # check says the same, with exit 2
    code, _, err = run_cli(capsys, "check", str(path))
    assert code == 2 and needle in err


def test_every_problem_is_one_line_of_its_own(base_text, write, tmp_path, capsys):
    """A PPC section without its gains: the schema finds four missing fields and the CLI prints
    all four (not only the first), each naming its field, then exits 2 with nothing written."""
    path = write(base_text.replace('kind = "gravity_compensation"', 'kind = "ppc"'))
    out = tmp_path / "out"
    for verb in (["run", str(path), "--out", str(out)], ["check", str(path)]):
        code, _, err = run_cli(capsys, *verb)
        lines = [l for l in err.strip().splitlines() if l.startswith("coopmanip: error:")]
        assert code == 2, err
        fields = ["controller.g_s", "controller.g_v", "controller.funnels_s", "controller.funnels_v"]
        assert [f for f in fields if any(f"{f}: add it" in l for l in lines)] == fields, err
        assert len(lines) == 4, err
    assert not out.exists()


@pytest.mark.parametrize(
    "old, new",
    [
        ("m_star = [1.0, 1.0]", "m_star = [1.0, 3.0]"),  # positive weights exist: the message names them
        # a grasp 2 cm above the other: the centre of mass is off the segment between them, no weights
        ("grasp = { position = [0.0675, 0.0, 0.0], rpy", "grasp = { position = [0.0675, 0.0, 0.02], rpy"),
    ],
)
def test_an_infeasible_m_star_names_the_field_and_a_fix_that_works_here(old, new, base_text, write, capsys):
    """The refusal names distribution.m_star with the offset in mm (no numpy arrays), and its fix,
    applied to this very layout, makes check pass."""
    bad = base_text.replace(old, new, 1)
    code, _, err = run_cli(capsys, "check", str(write(bad)))
    (line,) = [l for l in err.splitlines() if l.startswith("coopmanip: error:")]
    assert code == 2 and line.startswith("coopmanip: error: distribution.m_star: the m*-weighted centroid"), err
    assert " mm from the object's centre of mass" in line and "array" not in line and "0.0333" not in line
    assert "coopmanip.models" not in line  # a scenario option, not a Python function
    if "give m_star = [" in line:
        fixed = bad.replace("m_star = [1.0, 3.0]", "m_star = " + line.split("give m_star = ")[1].split("]")[0] + "]")
    else:
        assert 'method = "moore_penrose"' in line
        fixed = bad.replace("[distribution]", '[distribution]\nmethod = "moore_penrose"')
    assert fixed != bad
    code, out, err = run_cli(capsys, "check", str(write(fixed, "fixed.toml")))
    assert code == 0 and "feasible" in out, err


def test_printed_experiment_puts_the_initial_error_on_the_funnel_boundary(base_text, write, capsys):
    """The paper's printed x_O(0) = [0.3, 0, 0.15] with the printed trajectory gives |e_z(0)| = rho_z(0) = 0.05."""
    text, _ = scenario_text("paper-exp-ppc")
    text = text.replace("position = [0.3, 0.0, 0.10]", "position = [0.3, 0.0, 0.15]")
    code, _, err = run_cli(capsys, "check", str(write(text)))
    assert code == 2
    assert "e_s[z]" in err and "not strictly inside" in err and "ratio 1.0000" in err


def test_unwritable_output(base_text, write, tmp_path, capsys):
    if os.geteuid() == 0:
        # root ignores permission bits: use a path under a regular file instead
        blocker = tmp_path / "file"
        blocker.write_text("x")
        target = blocker / "out"
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        target = ro / "out"
    code, _, err = run_cli(capsys, "run", str(write(base_text)), "--out", str(target))
    assert code == 2 and "--out" in err and "Traceback" not in err
    assert not target.exists()


def test_unknown_scenario_name(capsys):
    code, _, err = run_cli(capsys, "show", "paper-sim-nothing")
    assert code == 2 and "built-in" in err and "paper-sim-adaptive" in err


def test_no_traceback_from_the_real_executable(base_text, write, tmp_path):
    path = write(base_text.replace("mass = 0.062", "mass = -1.0"))
    p = subprocess.run(
        [sys.executable, "-m", "coopmanip.cli", "run", str(path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and p.stderr.startswith("coopmanip: error: ")
    assert "object.mass" in p.stderr and "positive" in p.stderr


def test_failed_run_creates_no_folders(base_text, write, tmp_path, capsys):
    """Bad input into a nested, missing --out leaves no folder at any level."""
    path = write(base_text.replace("mass = 0.062", "mass = 0.0"))
    code, _, _ = run_cli(capsys, "run", str(path), "--out", str(tmp_path / "a" / "b" / "c"))
    assert code == 2 and not (tmp_path / "a").exists()
    code, _, _ = run_cli(capsys, "run", str(write(base_text)), "--out", str(tmp_path / "a" / "b" / "c"))
    assert code == 0 and (tmp_path / "a" / "b" / "c" / "results.h5").is_file()
    assert not [p for p in tmp_path.rglob(".*partial*")]
