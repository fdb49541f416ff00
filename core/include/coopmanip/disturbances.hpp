// The paper's unmodelled disturbances on the true plant, and the forcing of one step
// (mirror of coopmanip/sim/disturbances.py, coopmanip/models/disturbance.py and the
// forcing closure of coopmanip/sim/runner.py: simulate).
//
// The paper writes them on the left-hand side of the dynamics, so the plant applies
// -J_i^T d_i to agent i's joints and -d_O to the object (task coordinates, lifted to 6-D):
//   d_i = (||q_i|| sin(w_i t + phi_i) 1 + qdot_i) (.) dbar_i
//   d_O = (||x_O|| sin(w_O t + phi_O) 1 + v_O) (.) dbar_O
#pragma once

#include <vector>

#include "coopmanip/plant.hpp"

namespace coopmanip
{
  /// The paper's d_i on agent `agent`; `dbar` has one entry per task coordinate.
  struct PaperAgentDisturbance
  {
    int agent;
    VectorXd dbar;
    double omega, phase;
  };

  /// Which norm of the object pose enters d_O: ||x_O|| (position and roll-pitch-yaw) or
  /// the literal ||xdot_O|| = ||J_O(eta) v_O|| (singular at pitch +-pi/2).
  enum class ObjectNorm
  {
    Pose,
    PoseRate
  };

  /// The paper's d_O; `dbar` has one entry per task coordinate.
  struct PaperObjectDisturbance
  {
    VectorXd dbar;
    double omega, phase;
    ObjectNorm object_norm = ObjectNorm::Pose;
  };

  /// Everything applied to the plant during one step: the arm torques held over the step
  /// (plant nv; the object's entries are ignored) and the disturbances, evaluated at
  /// every dynamics evaluation (every RK4 stage) at that stage's (t, q, v).
  struct Forcing
  {
    VectorXd tau_held;
    std::vector<PaperAgentDisturbance> agent_disturbances;
    std::vector<PaperObjectDisturbance> object_disturbances;
  };

  /// Refuse disturbances the paper's model does not cover (agent out of range, redundant
  /// arm, dbar of the wrong size): std::invalid_argument, as the Python reference raises.
  void checkForcing(const PlantModel & plant, const Forcing & forcing);

  /// Diagonal of delta_i = ||q_i|| sin(w t + phi) 1 + qdot_i into `delta` (paper_delta_agent).
  void paperDeltaAgent(double t, const Eigen::Ref<const VectorXd> & q_i,
                       const Eigen::Ref<const VectorXd> & dq_i, double omega, double phase,
                       Eigen::Ref<VectorXd> delta);

  /// Roll-pitch-yaw [phi, theta, psi] of R = Rz(psi) Ry(theta) Rx(phi), theta in [-pi/2, pi/2]
  /// (coopmanip.conventions.rpy_from_matrix).
  Vector3d rpyFromMatrix(const Matrix3d & R);

  /// ||x_O|| or ||xdot_O|| restricted to the task coordinates (object_pose_norm).
  double objectPoseNorm(const TaskSpace & task, const Vector3d & p_WO, const Matrix3d & R_WO,
                        const Vector6d & v_O, ObjectNorm which);

  /// Adds -J_i^T d_i to tau's agent slice (PaperAgentDisturbance.joint_torque).
  void addJointTorque(const PlantModel & plant, PlantData & data, const PaperAgentDisturbance & d,
                      double t, const VectorXd & q, const VectorXd & v, VectorXd & tau);

  /// -lift(d_O), the wrench on the object at O in world axes (PaperObjectDisturbance.object_wrench).
  Vector6d objectWrench(const PlantModel & plant, const PaperObjectDisturbance & d, double t,
                        const VectorXd & q, const VectorXd & v);

  /// The forcing at (t, q, v): tau (nv) and the object wrench; returns false when no
  /// object disturbance acts (Python: None).
  bool evalForcing(const PlantModel & plant, PlantData & data, const Forcing & forcing, double t,
                   const VectorXd & q, const VectorXd & v, VectorXd & tau, Vector6d & object_wrench_W);
} // namespace coopmanip
