"""No heap allocation in the compiled plant step or the per-arm terms, beyond Pinocchio's.

A tiny malloc-counting shim is compiled and LD_PRELOADed into a child Python; the
difference between running 101 and 1 calls inside C++ (``_step_n``, ``_arm_terms_n``)
cancels the allocations of the call itself (argument and result conversion), leaving
those of 100 calls. Skipped when no C compiler is available.

Pinocchio 4.1's ``constraintDynamics`` itself allocates (a few small blocks per call,
in ``ConstraintCholeskyDecomposition::compute`` / ``updateDamping``), as it does under
the Python reference; the step is checked to add none of its own: its count equals
the dynamics evaluations times the count of a bare ``constraintDynamics`` call.
"""

import os
import shutil
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("coopmanip_core")

SHIM = r"""
#include <stddef.h>
extern void *__libc_malloc(size_t);
extern void *__libc_calloc(size_t, size_t);
extern void *__libc_realloc(void *, size_t);
extern void *__libc_memalign(size_t, size_t);
static volatile int counting = 0;
static volatile long count = 0;
void alloc_count_start(void) { count = 0; counting = 1; }
long alloc_count_stop(void) { counting = 0; return count; }
void *malloc(size_t n) { if (counting) count++; return __libc_malloc(n); }
void *calloc(size_t a, size_t b) { if (counting) count++; return __libc_calloc(a, b); }
void *realloc(void *p, size_t n) { if (counting) count++; return __libc_realloc(p, n); }
void *memalign(size_t a, size_t n) { if (counting) count++; return __libc_memalign(a, n); }
void *aligned_alloc(size_t a, size_t n) { if (counting) count++; return __libc_memalign(a, n); }
int posix_memalign(void **p, size_t a, size_t n) {
  if (counting) count++;
  *p = __libc_memalign(a, n);
  return *p ? 0 : 12;
}
"""

CHILD = textwrap.dedent(
    """
    import ctypes, numpy as np
    import coopmanip_core as cc
    from coopmanip.sim.compiled import convert
    from coopmanip.models.layouts import four_ur5_box, two_planar_widowx
    from coopmanip.models.arm import load_arm
    from coopmanip.sim import plant as P
    from coopmanip.sim.disturbances import PaperAgentDisturbance, PaperObjectDisturbance
    lib = ctypes.CDLL(None)
    lib.alloc_count_stop.restype = ctypes.c_long

    def counted(f):
        lib.alloc_count_start(); f(); return lib.alloc_count_stop()

    out = []
    for L in (four_ur5_box(), two_planar_widowx()):
        truth = [P.ArmTruth(viscous_friction=0.3, coulomb_friction=0.1, coulomb_smoothing=0.02)] * len(L.arms)
        plant = P.build_plant(L.arms, L.grasps, L.obj, truth)
        cp = convert.plant_from_python(plant); cd = cp.create_data()
        q, v = P.consistent_state(plant, L.X_WO)
        k = plant.arms[0].task.dim
        F = convert.forcing_from_python(plant, [PaperAgentDisturbance(0, [1.0] * k, 1.0, 0.0),
                                           PaperObjectDisturbance([1.0] * k, 1.0, 0.0)],
                                   0.1 * np.ones(plant.model.nv))
        tau = 0.1 * np.ones(plant.model.nv)
        cc._core._constraint_dynamics_n(cp, cd, q, v, tau, 3)
        b1 = counted(lambda: cc._core._constraint_dynamics_n(cp, cd, q, v, tau, 1))
        b101 = counted(lambda: cc._core._constraint_dynamics_n(cp, cd, q, v, tau, 101))
        bare = (b101 - b1) / 100  # inside Pinocchio's constraintDynamics, per call
        for scheme, evals in (("rk4", 4), ("rk3", 3), ("semi_implicit_euler", 1)):
            cc._core._step_n(cp, cd, 0.0, q, v, 1e-3, F, 3, scheme, True)  # warm up
            n1 = counted(lambda: cc._core._step_n(cp, cd, 0.0, q, v, 1e-3, F, 1, scheme, True))
            n101 = counted(lambda: cc._core._step_n(cp, cd, 0.0, q, v, 1e-3, F, 101, scheme, True))
            out.append((n101 - n1) / 100 - evals * bare)
        arm = convert.arm_from_python(L.arms[0]); ad = arm.create_data()
        qa, va = q[: arm.nq], v[: arm.nv] + 0.1
        vr = np.ones(arm.rows.__len__())
        cc._core._arm_terms_n(arm, ad, qa, va, vr, vr, 3)
        a1 = counted(lambda: cc._core._arm_terms_n(arm, ad, qa, va, vr, vr, 1))
        a101 = counted(lambda: cc._core._arm_terms_n(arm, ad, qa, va, vr, vr, 101))
        out.append((a101 - a1) / 100)
        out.append(bare)
    print("STEP_ALLOCS", out)
    """
)


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler for the malloc-counting shim")
def test_step_does_not_allocate(tmp_path):
    src = tmp_path / "count.c"
    src.write_text(SHIM)
    so = tmp_path / "libcount.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-O1", "-o", str(so), str(src)], check=True)
    env = dict(os.environ, LD_PRELOAD=str(so))
    r = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("STEP_ALLOCS")][0]
    allocs = eval(line.split(" ", 1)[1])
    # Per layout (UR5, planar): rk4, rk3 and semi-implicit Euler steps (projection on) beyond
    # the chain solve, the arm terms (task_regressor + task_dynamics), and the bare chain
    # solve itself: block-wise on the UR5 chain (ours: must not allocate either), Pinocchio's
    # constraintDynamics on the planar one (reported, not ours).
    ours = allocs[:9]
    assert ours == [0] * 9, allocs
