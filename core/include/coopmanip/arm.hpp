// One robot arm on Pinocchio: kinematics, joint- and task-space dynamics, regressors
// (mirror of coopmanip/models/arm.py; the same names in C++ style).
//
// Frames (Drake monogram): W world, E end-effector. Twists are [linear; angular] in
// world-aligned axes, the linear part being the velocity of the frame origin
// (Pinocchio's LOCAL_WORLD_ALIGNED). Units: m, rad, s, kg, N, N m.
//
// Every function takes (model, data, q[, v, ...]) and returns a reference into
// `data` (valid until the next call with the same data). None allocates on the heap
// once `data` exists.
#pragma once

#include <Eigen/LU>

#include "coopmanip/fwd.hpp"
#include "coopmanip/task.hpp"

namespace coopmanip
{
  struct ArmData;

  /// An arm placed in the world, read-only after construction (Python: ArmModel).
  ///
  /// `model` has the base placement X_WB folded in (every placement it computes is in
  /// the world frame); `ee_frame_id` is the end-effector frame E; task Jacobians with
  /// a larger 1-norm condition number than `max_condition` are refused as singular.
  struct ArmModel
  {
    std::string name;
    pinocchio::Model model;
    pinocchio::FrameIndex ee_frame_id;
    TaskSpace task;
    double max_condition;

    ArmModel(
      std::string name,
      const pinocchio::Model & model,
      pinocchio::FrameIndex ee_frame_id,
      TaskSpace task,
      double max_condition = 1e4);

    int nq() const { return model.nq; }
    int nv() const { return model.nv; }
    bool isRedundant() const { return nv() > task.dim(); }
    /// Length of theta: 10 per body, then one armature per degree of freedom.
    int nparams() const { return 10 * (model.njoints - 1) + model.nv; }

    ArmData createData() const;
  };

  /// Task-space terms M_i vdot + C_i v + g_i = u_i of a square arm (Python: TaskDynamics).
  struct TaskDynamics
  {
    MatrixXd J, Jdot, J_inv, M, C;
    VectorXd g;
  };

  /// Scratch space of one arm; not shared between agents or threads (Python: ArmData).
  struct ArmData
  {
    explicit ArmData(const ArmModel & arm);

    pinocchio::Data pin_data;

    // Results (named after the Python functions that return them).
    SE3 X_WE;           ///< eePlacement
    Matrix6Xd J_WE_W;   ///< eeJacobian (6 x nv)
    Matrix6Xd dJ_WE_W;  ///< eeJacobianDot (6 x nv)
    Vector6d v_WE_W;    ///< eeTwist
    MatrixXd M;         ///< massMatrix (nv x nv, symmetric)
    MatrixXd C;         ///< coriolisMatrix (nv x nv)
    VectorXd g;         ///< gravityTorque (nv)
    MatrixXd Y;         ///< jointRegressor (nv x nparams)
    MatrixXd J;         ///< taskJacobian (k x nv)
    TaskDynamics td;    ///< taskDynamics
    MatrixXd Y_task;    ///< taskRegressor (k x nparams)

    // Scratch.
    VectorXd zero, v_plus, v_minus, qd_r, qdd_r, tmp_k, tmp_k2;
    MatrixXd Y_a, Y_p, tmp_kn, tmp_nk, tmp_nn, tmp_kk;
    Eigen::PartialPivLU<MatrixXd> lu;
  };

  // --- kinematics ---------------------------------------------------------------

  /// X_WE: end-effector pose in the world.
  const SE3 & eePlacement(const ArmModel & arm, ArmData & data, const VectorXd & q);

  /// J_WE_W (6 x nv): [pdot_E; omega_E] = J qdot in world axes.
  const Matrix6Xd & eeJacobian(const ArmModel & arm, ArmData & data, const VectorXd & q);

  /// d/dt J_WE_W along qdot = v (6 x nv), world-aligned.
  const Matrix6Xd &
  eeJacobianDot(const ArmModel & arm, ArmData & data, const VectorXd & q, const VectorXd & v);

  /// [pdot_E; omega_E] in world axes.
  const Vector6d &
  eeTwist(const ArmModel & arm, ArmData & data, const VectorXd & q, const VectorXd & v);

  // --- joint-space dynamics -------------------------------------------------------

  /// M(q), symmetric, armature included.
  const MatrixXd & massMatrix(const ArmModel & arm, ArmData & data, const VectorXd & q);

  /// Christoffel-form C(q, qdot): Mdot - 2C is skew-symmetric.
  const MatrixXd &
  coriolisMatrix(const ArmModel & arm, ArmData & data, const VectorXd & q, const VectorXd & v);

  /// g(q) (N m) with the model's gravity.
  const VectorXd & gravityTorque(const ArmModel & arm, ArmData & data, const VectorXd & q);

  /// theta: 10 parameters per body (Pinocchio order, about the joint frame), then one
  /// armature per degree of freedom. Allocates (it is not a hot-path function).
  VectorXd inertialParameters(const ArmModel & arm);

  /// Slotine-Li regressor Y with Y theta = M a_r + C(q, v) v_r + g: polarization of
  /// computeJointTorqueRegressor, C(q, v) v_r = 1/4 [c(v + v_r) - c(v - v_r)], plus
  /// the armature columns diag(a_r).
  const MatrixXd & jointRegressor(
    const ArmModel & arm,
    ArmData & data,
    const VectorXd & q,
    const VectorXd & v,
    const VectorXd & v_r,
    const VectorXd & a_r);

  // --- task space -----------------------------------------------------------------

  /// P J_WE_W (k x nv) with the arm's task selection P.
  const MatrixXd & taskJacobian(const ArmModel & arm, ArmData & data, const VectorXd & q);

  /// J^-1 into J_inv through `lu` (its factorization of J), refusing redundant arms and
  /// (near-)singular configurations: SingularConfigurationError when the 1-norm condition
  /// number reaches arm.max_condition (Python: models/arm.py _square_inverse, same test and
  /// messages). No allocation once lu and J_inv have J's size.
  void squareInverse(const ArmModel & arm, Eigen::PartialPivLU<MatrixXd> & lu, const MatrixXd & J, MatrixXd & J_inv);

  /// Task-space M_i, C_i, g_i at (q, v); throws SingularConfigurationError on singular
  /// or redundant arms (1-norm condition number >= max_condition).
  const TaskDynamics &
  taskDynamics(const ArmModel & arm, ArmData & data, const VectorXd & q, const VectorXd & v);

  /// Task-space Slotine-Li regressor Y_i (k x nparams): Y_i theta = M_i a_r + C_i v_r + g_i,
  /// Y_i = J^-T Y_SL(q, v, J^-1 v_r, J^-1 (a_r - Jdot J^-1 v_r)).
  const MatrixXd & taskRegressor(
    const ArmModel & arm,
    ArmData & data,
    const VectorXd & q,
    const VectorXd & v,
    const VectorXd & v_r,
    const VectorXd & a_r);

} // namespace coopmanip
