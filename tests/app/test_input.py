"""Strict scenario input: no text or boolean becomes a number, every error listed, the BOM handled."""

import logging

import pytest

from coopmanip.app.scenario import MAX_ERRORS, ScenarioError, load_scenario, parse_scenario

BASE = load_scenario("paper-exp-adaptive")[1]


def errors(text: str) -> list[str]:
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text)
    return str(e.value).splitlines()


@pytest.mark.parametrize(
    "old, new, field, fix",
    [
        ("mass = 0.062", 'mass = "0.062"', "object.mass", "remove the quotes"),
        ("mass = 0.062", "mass = true", "object.mass", "not numbers"),
        ("K_v = [3.5, 0.5, 0.5]", "K_v = [3.5, false, 0.5]", "controller.K_v[1]", "not numbers"),
        ("duration = 70.0", 'duration = "70"', "simulation.duration", "remove the quotes"),
        ("log_every = 8", "log_every = 8.0", "simulation.log_every", "without a decimal point"),
        ("log_every = 8", "log_every = true", "simulation.log_every", "not numbers"),
        ("[simulation.sensor]\n", "[simulation.sensor]\ndelay_samples = true\n", "sensor.delay_samples", "0 or 1"),
    ],
)
def test_no_coercion_to_numbers(old, new, field, fix):
    assert old in BASE
    (line,) = errors(BASE.replace(old, new, 1))
    assert field in line and fix in line


def test_integers_are_numbers():
    scn = parse_scenario(BASE.replace("mass = 0.062", "mass = 2"))
    assert scn.object.mass == 2.0 and isinstance(scn.object.mass, float)


@pytest.mark.parametrize("value", ["inf", "-inf", "nan", "0.0", "-1.0"])
def test_gains_must_be_finite_and_positive(value):
    (line,) = errors(BASE.replace("gamma_i = ", f"gamma_i = {value}\n#", 1))
    assert "controller.gamma_i" in line and ("finite" in line or "positive" in line)


def test_every_error_is_listed_one_line_each():
    bad = (
        BASE.replace("mass = 0.062", 'mass = "0.062"\ncolour = "red"')
        .replace("duration = 70.0", "duration = true")
        .replace("k_p = 50.0", "k_p = inf")
    )
    lines = errors(bad)
    fields = ["object.mass", "object.colour", "controller.k_p", "simulation.duration"]
    assert len(lines) == len(fields)
    for f in fields:
        assert sum(f in line for line in lines) == 1, f


def test_at_most_ten_errors_then_the_count():
    extra = "\n".join(f"unknown_{k} = 1" for k in range(13))
    lines = errors(extra + "\n" + BASE)
    assert len(lines) == MAX_ERRORS + 1
    assert all("unknown_" in line and "remove it" in line for line in lines[:-1])
    assert lines[-1] == f"... and {13 - MAX_ERRORS} more"


def test_utf8_bom_is_ignored_and_said(tmp_path, caplog):
    """Decision: a file saved with a BOM (Windows editors) is read without it, with a warning."""
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf" + BASE.encode())
    with caplog.at_level(logging.WARNING, logger="coopmanip.app.scenario"):
        scn, text = load_scenario(str(p))
    assert scn.object.mass == 0.062 and not text.startswith("\ufeff")
    assert "byte-order mark" in caplog.text
