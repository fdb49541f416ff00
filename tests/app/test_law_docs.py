"""What is derived from the laws' declarations: the scenario schema, the docs' tables, tune's
defaults, the compiled parameters and the results layout agree with each LawSchema."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from coopmanip.app.controllers import CONTROLLERS
from coopmanip.app.law_docs import update_docs
from coopmanip.app.scenario import parse_scenario
from coopmanip.app.tune_space import DEFAULT_GAINS
from coopmanip.cli import main
from coopmanip.control.laws import LAWS

ROOT = Path(__file__).resolve().parents[2]


def test_the_docs_tables_are_the_declarations():
    """docs/scenarios.md's tables are regenerated from the schemas: python -c 'from
    coopmanip.app.law_docs import update_docs; update_docs("docs/scenarios.md")' after a change."""
    assert update_docs(ROOT / "docs" / "scenarios.md", check=True), "docs/scenarios.md: regenerate the law tables"


@pytest.mark.parametrize("kind", list(LAWS))
def test_each_law_has_its_spec(kind):
    """Every declared scenario field is a key of the spec, with the declared default; nothing else
    is (but the fields every controller has)."""
    law, spec = LAWS[kind], CONTROLLERS[kind]
    fields = {f.name: f for f in law.schema.scenario_fields()}
    assert set(spec.model_fields) == set(fields) | {"kind", "update_on_failure", "internal_wrench"}
    for name, f in fields.items():
        d = f.scenario_default
        default = spec.model_fields[name].default
        if d is dataclasses.MISSING:
            assert spec.model_fields[name].is_required(), name
        else:
            assert default == (list(d) if isinstance(d, tuple) else d), name
    assert spec.positive_fields == {n for n, f in fields.items() if f.spec.positive}
    assert DEFAULT_GAINS.get(kind, ()) == law.schema.tuned_paths()


def test_a_declared_bound_is_enforced_with_its_message():
    text = """
name = "b"
[[arms]]
robot = "planar_widowx"
grasp = { position = [-0.0675, 0.0, 0.0] }
[object]
size = [0.135, 0.044, 0.044]
mass = 0.062
[trajectory]
kind = "constant"
position = [0.3, 0.0, 0.10]
[controller]
kind = "ppc_authors"
g_s = 0.05
g_v = -1.0
funnels_s = { value = 0.03, decay = 0.2, rho_inf = 0.02 }
funnels_v = { value = 5.0, decay = 0.2, rho_inf = 5.0 }
xi_s_max = 1.5
[simulation]
duration = 0.1
"""
    with pytest.raises(Exception) as e:
        parse_scenario(text)
    msg = str(e.value)
    assert "controller.g_v: must be positive" in msg and "controller.xi_s_max: must be below 1" in msg


def test_laws_verb(capsys):
    assert main(["laws", "ppc"]) == 0
    out = capsys.readouterr().out
    assert "`g_s`" in out and "Compiled twin: `control::PPCController`" in out and "funnels_s.*.decay" in out
    assert main(["laws", "nope"]) == 2
