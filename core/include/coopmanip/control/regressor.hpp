// The task-space Slotine-Li regressor of the adaptive law, fused into one pass.
//
// Same quantity as coopmanip::taskRegressor (arm.hpp; Python models/arm.py
// task_regressor): Y_i = J^-T Y_SL(q, v, qdot_r, qddot_r) with qdot_r = J^-1 v_r,
// qddot_r = J^-1 (a_r - Jdot qdot_r) and the polarized joint regressor
//   Y_SL = Y(q, 0, qddot_r) + 1/4 [Y(q, v + qdot_r, 0) - Y(q, v - qdot_r, 0)]   (+ armature diag(qddot_r)).
// taskRegressor runs Pinocchio's computeJointTorqueRegressor three times, each with an
// O(n^2) backward sweep of 6x10 body regressors (~3.5 us each on a UR5). Every term is
// linear in the body regressors, so here the three are combined per body first and
// accumulated once, in world axes, from the kinematics computeJointJacobiansTimeVariation
// leaves in pin_data (oMi, v, ov, J, dJ):
//   body i:  B_i = B(0, a_i) + 1/4 [B(v_i + r_i, 0) - B(v_i - r_i, 0)]      (body axes)
//   a_i = sum_{j <= i} J_j qddot_r_j + 1/2 [dJ_j qdot_r_j + (ov_j(qdot_r) x J_j) v_j] - g
//   Y_SL[j, block i] = J_j^T (X_0i^* B_i)   for every joint j supporting body i,
// with r_i the body velocity of qdot_r and B(v, a) Pinocchio's bodyRegressor. The
// velocity-product identity d/dt J_j = ov_j x J_j holds for 1-DoF joints with a constant
// motion subspace (revolute, prismatic, unbounded revolute); other arms use taskRegressor.
#pragma once

#include <vector>

#include "coopmanip/control/common.hpp"

namespace coopmanip
{
  namespace control
  {
    /// Scratch of fusedTaskRegressor; results Y (joint, nv x nparams) and Y_task (k x nparams).
    struct TaskRegressorData
    {
      explicit TaskRegressorData(const ArmModel & arm);

      bool fused;  ///< every joint 1-DoF with a constant subspace (else taskRegressor is used)
      MatrixXd J_inv, Jdot, Y, Y_task;
      VectorXd qd_r, qdd_r, tmp_k, tmp_k2;
      Eigen::PartialPivLU<MatrixXd> lu;
      std::vector<Vector6d> ov_r, acc;  ///< per joint: world velocity of qdot_r, acceleration terms
    };

    /// Whether the fused regressor applies to `arm` (see the header comment).
    bool fusedRegressorApplies(const ArmModel & arm);

    /// Y (nv x nparams), Y theta = M a_r + C(q, v) v_r + g, from the kinematics that
    /// computeJointJacobiansTimeVariation(q, v) left in data.pin_data (joint space).
    const MatrixXd & fusedJointRegressor(const ArmModel & arm, ArmData & data, TaskRegressorData & rd,
                                         const VectorXd & v, const VectorXd & v_r, const VectorXd & a_r);

    /// The factors of the task regressor, Y_i = J^-1^T Y: rd.J_inv and the joint regressor rd.Y
    /// at (qdot_r, qddot_r) when the fused form applies (rd.fused; rd.Y_task is then not
    /// formed), else rd.Y_task from taskRegressor. Throws as fusedTaskRegressor.
    void taskRegressorTerms(const ArmModel & arm, ArmData & data, TaskRegressorData & rd, const MatrixXd & J,
                            const VectorXd & q, const VectorXd & v, const VectorXd & v_r, const VectorXd & a_r);

    /// The task regressor Y_i (k x nparams) at (q, v) for task references (v_r, a_r); `J` is
    /// the task Jacobian at q (the observation's). Throws SingularConfigurationError with the
    /// messages of taskRegressor (redundant arm, condition number >= max_condition).
    /// Falls back to taskRegressor when the fused form does not apply.
    const MatrixXd & fusedTaskRegressor(const ArmModel & arm, ArmData & data, TaskRegressorData & rd,
                                        const MatrixXd & J, const VectorXd & q, const VectorXd & v,
                                        const VectorXd & v_r, const VectorXd & a_r);
  } // namespace control
} // namespace coopmanip
