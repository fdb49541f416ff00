"""The paper's coupled dynamics: Lemma 1 and consistency with the agents' own terms."""

import numpy as np
import pytest

from coopmanip.dynamics.coupled import AgentState, coupled_dynamics
from coopmanip.models.chain import solve_chain_state


def chain_states(arms, grasps, X_WO, v_O):
    datas = [a.create_data() for a in arms]
    st = solve_chain_state(arms, datas, grasps, X_WO, v_O)
    return datas, st


def agents_at(arms, datas, grasps, qs, vs):
    return [AgentState(a, d, g, q, v) for a, d, g, q, v in zip(arms, datas, grasps, qs, vs)]


@pytest.mark.parametrize("layout", ["four_ur5", "two_planar"])
def test_lemma_1_skew_symmetry(request, rng, layout):
    arms, grasps, obj, X_WO = request.getfixturevalue(layout)
    task = arms[0].task
    worst = 0.0
    for _ in range(3):
        v_O = task.lift(task.vec(rng.normal(size=6) * 0.5))
        datas, st = chain_states(arms, grasps, X_WO, v_O)
        cd = coupled_dynamics(agents_at(arms, datas, grasps, st.q, st.v), obj)
        assert np.allclose(cd.M, cd.M.T) and np.linalg.eigvalsh(cd.M)[0] > 0
        assert np.allclose(cd.v_O, task.vec(v_O), atol=1e-9)
        h = 1e-6
        Mp = coupled_dynamics(agents_at(arms, datas, grasps, [q + h * v for q, v in zip(st.q, st.v)], st.v), obj).M
        Mm = coupled_dynamics(agents_at(arms, datas, grasps, [q - h * v for q, v in zip(st.q, st.v)], st.v), obj).M
        N = (Mp - Mm) / (2 * h) - 2 * cd.C
        worst = max(worst, np.abs(N + N.T).max() / np.abs(cd.M).max())
    assert worst < 1e-6


def test_coupled_terms_assemble_agent_and_object_terms(four_ur5, rng):
    """G^T u with u_i = M_i vdot_i + C_i v_i + g_i, plus the object's own, equals M~ a + C~ v + g~."""
    from coopmanip.models.arm import task_dynamics
    from coopmanip.models.grasp import grasp_jacobian, grasp_jacobian_dot
    from coopmanip.models.object import object_coriolis_matrix, object_gravity, object_mass_matrix

    arms, grasps, obj, X_WO = four_ur5
    v_O, a_O = rng.normal(size=6), rng.normal(size=6)
    datas, st = chain_states(arms, grasps, X_WO, v_O)
    cd = coupled_dynamics(agents_at(arms, datas, grasps, st.q, st.v), obj)
    th, R = obj.parameters(), X_WO.rotation
    total = object_mass_matrix(th, R) @ a_O + object_coriolis_matrix(th, R, v_O) @ v_O + object_gravity(th, R)
    for a, d, g, q, v in zip(arms, datas, grasps, st.q, st.v):
        p = R @ g.p_EO_O
        td = task_dynamics(a, d, q, v)
        vi = grasp_jacobian(p) @ v_O
        ai = grasp_jacobian(p) @ a_O + grasp_jacobian_dot(p, v_O[3:]) @ v_O
        total += grasp_jacobian(p).T @ (td.M @ ai + td.C @ vi + td.g)
    assert np.allclose(cd.M @ a_O + cd.C @ v_O + cd.g, total, atol=1e-9)
