// The "true world": N arms and the object as one Pinocchio model with 6-D weld
// constraints (mirror of coopmanip/sim/plant.py).
//
// State: q (plant nq) and v (plant nv). Agent i's joints are q.segment(q_start[i],
// arms[i].nq()); the object is q.segment(object_q, 7) = [p_WO, quat_xyzw] and
// v.segment(object_v, 6) is its *body* twist [R^T pdot_O; R^T omega_O].
#pragma once

#include <utility>
#include <vector>

#include <Eigen/Cholesky>

#include <pinocchio/constraints.hpp>
#include <pinocchio/algorithm/proximal.hpp>

#include "coopmanip/arm.hpp"

namespace coopmanip
{
  typedef pinocchio::RigidConstraintModel RigidConstraintModel;
  typedef pinocchio::RigidConstraintData RigidConstraintData;
  typedef pinocchio::RigidConstraintModelVector RigidConstraintModelVector;
  typedef pinocchio::RigidConstraintDataVector RigidConstraintDataVector;
  typedef pinocchio::ProximalSettingsTpl<double> ProximalSettings;

  struct PlantData;

  /// Scratch of one arm's block of the chain (blockwise.hpp), sized once.
  struct BlockwiseArm
  {
    explicit BlockwiseArm(int nv);
    Eigen::LLT<MatrixXd> M_llt;  ///< M_i = L L^T (arm joint-space inertia with armature)
    Matrix6Xd A;                 ///< d(weld velocity error)/d(qdot_i), in the weld frame c1
    Eigen::Matrix<double, 6, 6> B;  ///< d(weld velocity error)/d(object body twist)
    MatrixXd Minv_At;            ///< M_i^-1 A^T (nv x 6)
    VectorXd b, Minv_b;          ///< b = tau_i - nle_i and M_i^-1 b
    Eigen::LLT<Eigen::Matrix<double, 6, 6>> D_llt;  ///< D = A M_i^-1 A^T (dynamics) or A A^T + ridge (projection)
    Eigen::Matrix<double, 6, 6> Dinv_B;
    Vector6d rhs, Dinv_e, f;     ///< weld acceleration target, D^-1 e, weld force
    SE3 oMc1;                    ///< the weld frame c1 (X_EO on the end-effector) in the world
  };

  /// Scratch of blockwise.hpp for the whole chain.
  struct BlockwiseData
  {
    std::vector<BlockwiseArm> arms;
    Eigen::Matrix<double, 6, 6> S;  ///< object Schur complement
    Eigen::LLT<Eigen::Matrix<double, 6, 6>> S_llt;
    Vector6d s, a_O;                ///< its right-hand side, the object body acceleration
  };

  /// One grasp weld: CONTACT_6D between `joint1_placement` on joint1 (the frame X_EO
  /// rigidly attached to end-effector E_i) and `joint2_placement` on joint2 (the
  /// object), reference frame LOCAL, Baumgarte gains (Kp, Kd) in 1/s^2, 1/s.
  struct GraspConstraint
  {
    pinocchio::JointIndex joint1_id;
    SE3 joint1_placement;
    pinocchio::JointIndex joint2_id;
    SE3 joint2_placement;
    double Kp, Kd;
    std::string name;
  };

  /// Immutable plant description (Python: PlantModel).
  struct PlantModel
  {
    pinocchio::Model model;
    std::vector<ArmModel> arms;         ///< the nominal arms (disturbances use their Jacobians)
    std::vector<Vector3d> p_EO_O;       ///< per grasp: O from E in object axes (Grasp.p_EO_O)
    std::vector<int> q_start, v_start;  ///< agent i: q.segment(q_start[i], arms[i].nq())
    pinocchio::JointIndex object_joint;
    int object_q, object_v;             ///< object: q.segment(object_q, 7), v.segment(object_v, 6)
    std::vector<pinocchio::FrameIndex> ee_frames;
    RigidConstraintModelVector constraints;  ///< one per grasp
    VectorXd viscous, coulomb, coulomb_smoothing;  ///< per arm joint (size object_v)
    /// Solve the chain block-wise (blockwise.hpp) instead of with constraintDynamics: true
    /// when asked for at construction and the chain allows it (spatial, every arm >= 6 dof).
    bool blockwise;
    /// Per arm: its local velocity columns that do not move its grasp frame (not in the
    /// support of the grasp joint, e.g. finger joints); zero columns of its weld Jacobian.
    std::vector<std::vector<int>> off_support;

    PlantModel(
      const pinocchio::Model & model,
      std::vector<ArmModel> arms,
      std::vector<Vector3d> p_EO_O,
      std::vector<int> q_start,
      std::vector<int> v_start,
      pinocchio::JointIndex object_joint,
      int object_q,
      int object_v,
      std::vector<pinocchio::FrameIndex> ee_frames,
      const std::vector<GraspConstraint> & constraints,
      VectorXd viscous,
      VectorXd coulomb,
      VectorXd coulomb_smoothing,
      bool blockwise = true);

    int nAgents() const { return static_cast<int>(arms.size()); }
    /// Planar task (fewer than 6 task coordinates): the welds are redundant out of plane.
    bool planar() const { return arms[0].task.dim() < 6; }
    /// The proximal settings PlantModel.create_data uses: planar chains need Pinocchio's
    /// proximal iterations (mu > 0) on their rank-deficient constraint Jacobian.
    ProximalSettings proximalSettings() const;

    PlantData createData() const;
  };

  /// Result of forwardDynamics (Python: PlantAcceleration). Rows of released grasps are 0.
  struct PlantAcceleration
  {
    VectorXd a;           ///< plant joint accelerations (nv)
    WrenchStack wrench_O; ///< (N, 6): wrench of each grasp on the object at O, world axes
    WrenchStack wrench_E; ///< (N, 6): the paper's f_i, the same wrench referred to E_i
  };

  /// Scratch space of the plant, with the currently active grasps (Python: PlantData).
  ///
  /// Not copyable: after initConstraintDynamics, Pinocchio's Data holds its constraint
  /// Cholesky factor as views into its own buffers, which a copy would leave dangling.
  struct PlantData
  {
    explicit PlantData(const PlantModel & plant);
    PlantData(const PlantData &) = delete;
    PlantData & operator=(const PlantData &) = delete;

    pinocchio::Data pin_data;
    std::vector<bool> active;
    RigidConstraintModelVector active_models;  ///< the active grasps' constraints, in order
    RigidConstraintDataVector active_datas;
    ProximalSettings prox;

    PlantAcceleration acc;  ///< forwardDynamics

    /// Block-wise chain solves so far, and how many fell back to constraintDynamics (an arm's
    /// block not positive definite: a singular arm); the loop reports the first.
    long blockwise_solves = 0, blockwise_fallbacks = 0;

    // Step results (integrate.hpp: step).
    VectorXd q_next, v_next;

    // Scratch: dynamics.
    VectorXd tau_total;
    // Scratch: projection (sized for the active set by setActiveGrasps).
    VectorXd residual, dq, q_tmp, lam, Jv;
    MatrixXd Jc, JJ;
    Eigen::LLT<MatrixXd> llt;
    // Scratch: RK4 and forcing.
    VectorXd a1, a2, a3, a4, v2, v3, v4, dq_stage, q_stage, tau_stage;
    std::vector<ArmData> arm_data;  ///< one per agent (disturbance Jacobians)
    std::vector<VectorXd> q_arm;    ///< one per agent: its joint slice of q
    std::vector<VectorXd> d_arm;    ///< one per agent: d_i (task dim)
    std::vector<VectorXd> jt_arm;   ///< one per agent: J_i^T d_i (arm nv)
    BlockwiseData blockwise;        ///< scratch of blockwise.hpp (sized when plant.blockwise)
  };

  /// Choose which grasp constraints act (an agent that lets go is removed). Allocates.
  void setActiveGrasps(const PlantModel & plant, PlantData & data, const std::vector<bool> & active);

  /// Joint friction of the true arms, -viscous qdot - coulomb tanh(qdot / smoothing),
  /// zero on the object's free-flyer; written to `out` (size nv).
  void frictionTorque(const PlantModel & plant, const VectorXd & v, VectorXd & out);

  /// Rotation R_WO of the object from the plant configuration (quaternion not normalized,
  /// as pin.Quaternion(q[object_q][3:7]).matrix()).
  Matrix3d objectRotation(const PlantModel & plant, const VectorXd & q);

  /// Constrained forward dynamics; results in data.acc.
  ///
  /// `tau` (nv): arm joint torques (the object's 6 entries are ignored and replaced by
  /// the body wrench of `object_wrench_W`, an external wrench at O in world axes; none
  /// when `object_wrench_W` is null). Joint friction is added. `wrenches = false` skips
  /// the grasp wrenches (left at zero).
  const PlantAcceleration & forwardDynamics(
    const PlantModel & plant,
    PlantData & data,
    const VectorXd & q,
    const VectorXd & v,
    const VectorXd & tau,
    const Vector6d * object_wrench_W = nullptr,
    bool wrenches = true);

  /// The accelerations only (no grasp wrenches); returns data.pin_data.ddq.
  const VectorXd & constrainedAcceleration(
    const PlantModel & plant,
    PlantData & data,
    const VectorXd & q,
    const VectorXd & v,
    const VectorXd & tau,
    const Vector6d * object_wrench_W = nullptr);

  /// Worst grasp error over the active grasps: (position in m, rotation angle in rad).
  std::pair<double, double>
  constraintResidual(const PlantModel & plant, PlantData & data, const VectorXd & q);

  /// Gauss-Newton projection of q onto the closed-chain manifold, then of v onto
  /// J_c v = 0, in place (Python: project_to_constraints, same ridge, same iteration rule
  /// and tolerance; the velocity projection reuses the last factorization).
  void projectToConstraints(
    const PlantModel & plant,
    PlantData & data,
    VectorXd & q,
    VectorXd & v,
    double tol = 1e-12,
    int max_iter = 3);

} // namespace coopmanip
