// Mirror of coopmanip/sim/disturbances.py, models/disturbance.py, the rpy conversion of
// coopmanip/conventions.py and the forcing closure of sim/runner.py.
#include "coopmanip/disturbances.hpp"

#include <cmath>
#include <cstdio>

#include <Eigen/LU>

namespace coopmanip
{
  void checkForcing(const PlantModel & plant, const Forcing & forcing)
  {
    if (forcing.tau_held.size() != plant.model.nv)
      throw std::invalid_argument("Forcing: tau_held must have the plant's nv entries");
    const int k = plant.arms[0].task.dim();
    for (const PaperAgentDisturbance & d : forcing.agent_disturbances)
    {
      if (d.agent < 0 || d.agent >= plant.nAgents())
        throw std::invalid_argument("PaperAgentDisturbance: agent index out of range");
      const ArmModel & arm = plant.arms[static_cast<std::size_t>(d.agent)];
      if (arm.nv() != arm.task.dim())
      {
        char buf[256];
        std::snprintf(
          buf, sizeof(buf),
          "agent %d: the paper's disturbance model needs as many joints as task coordinates; "
          "give a user disturbance function for redundant arms",
          d.agent);
        throw std::invalid_argument(buf);
      }
      if (d.dbar.size() != arm.task.dim())
        throw std::invalid_argument("PaperAgentDisturbance: dbar needs one entry per task coordinate");
    }
    for (const PaperObjectDisturbance & d : forcing.object_disturbances)
      if (d.dbar.size() != k)
        throw std::invalid_argument("PaperObjectDisturbance: dbar needs one entry per task coordinate");
  }

  void paperDeltaAgent(
    double t,
    const Eigen::Ref<const VectorXd> & q_i,
    const Eigen::Ref<const VectorXd> & dq_i,
    double omega,
    double phase,
    Eigen::Ref<VectorXd> delta)
  {
    const double s = q_i.norm() * std::sin(omega * t + phase);
    delta = (s + dq_i.array()).matrix();
  }

  Vector3d rpyFromMatrix(const Matrix3d & R)
  {
    const double theta = std::atan2(-R(2, 0), std::hypot(R(0, 0), R(1, 0)));
    double phi, psi;
    if (std::hypot(R(2, 1), R(2, 2)) < 1e-12)
    {
      // Exactly at gimbal lock only roll - yaw (or roll + yaw) is defined.
      psi = 0.0;
      phi = theta > 0 ? std::atan2(R(0, 1), R(1, 1)) : std::atan2(-R(0, 1), R(1, 1));
    }
    else
    {
      phi = std::atan2(R(2, 1), R(2, 2));
      psi = std::atan2(R(1, 0), R(0, 0));
    }
    return Vector3d(phi, theta, psi);
  }

  double objectPoseNorm(
    const TaskSpace & task, const Vector3d & p_WO, const Matrix3d & R_WO, const Vector6d & v_O,
    ObjectNorm which)
  {
    const Vector3d eta = rpyFromMatrix(R_WO);
    Vector6d x;
    if (which == ObjectNorm::Pose)
      x << p_WO, eta;
    else
    {
      // x_dot = J_O(eta) v_O with J_O = diag(I3, T(eta)^-1).
      const double th = eta[1], ps = eta[2];
      if (std::abs(std::cos(th)) < 1e-12)
      {
        char buf[160];
        std::snprintf(
          buf, sizeof(buf),
          "J_O is undefined at pitch theta = %.6f rad (representation singularity at +-pi/2)", th);
        throw std::invalid_argument(buf);
      }
      const double cth = std::cos(th), sth = std::sin(th), cps = std::cos(ps), sps = std::sin(ps);
      Matrix3d T;
      T << cth * cps, -sps, 0.0, cth * sps, cps, 0.0, -sth, 0.0, 1.0;
      const Matrix3d Ti = T.inverse();
      x.head<3>() = v_O.head<3>();
      x.tail<3>().noalias() = Ti * v_O.tail<3>();
    }
    double s = 0.0;
    for (int r : task.rows)
      s += x[r] * x[r];
    return std::sqrt(s);
  }

  void addJointTorque(
    const PlantModel & plant,
    PlantData & data,
    const PaperAgentDisturbance & d,
    double t,
    const VectorXd & q,
    const VectorXd & v,
    VectorXd & tau)
  {
    const std::size_t i = static_cast<std::size_t>(d.agent);
    const ArmModel & arm = plant.arms[i];
    VectorXd & qi = data.q_arm[i];
    qi = q.segment(plant.q_start[i], arm.nq());
    VectorXd & d_i = data.d_arm[i];
    paperDeltaAgent(t, qi, v.segment(plant.v_start[i], arm.nv()), d.omega, d.phase, d_i);
    d_i.array() *= d.dbar.array();
    const MatrixXd & J = taskJacobian(arm, data.arm_data[i], qi);
    data.jt_arm[i].noalias() = J.transpose() * d_i;
    tau.segment(plant.v_start[i], arm.nv()) -= data.jt_arm[i];
  }

  Vector6d objectWrench(
    const PlantModel & plant, const PaperObjectDisturbance & d, double t, const VectorXd & q,
    const VectorXd & v)
  {
    const TaskSpace & task = plant.arms[0].task;
    const Matrix3d R = objectRotation(plant, q);
    const Vector3d p = q.segment<3>(plant.object_q);
    const Vector6d nu = v.segment<6>(plant.object_v);
    Vector6d v_O;
    v_O.head<3>().noalias() = R * nu.head<3>();
    v_O.tail<3>().noalias() = R * nu.tail<3>();
    const double xn = objectPoseNorm(task, p, R, v_O, d.object_norm);
    const double s = xn * std::sin(d.omega * t + d.phase);
    Vector6d w = Vector6d::Zero();
    for (int k = 0; k < task.dim(); ++k)
    {
      const int r = task.rows[static_cast<std::size_t>(k)];
      w[r] = -((s + v_O[r]) * d.dbar[k]);
    }
    return w;
  }

  bool evalForcing(
    const PlantModel & plant,
    PlantData & data,
    const Forcing & forcing,
    double t,
    const VectorXd & q,
    const VectorXd & v,
    VectorXd & tau,
    Vector6d & object_wrench_W)
  {
    tau.head(plant.object_v) = forcing.tau_held.head(plant.object_v);
    tau.tail(plant.model.nv - plant.object_v).setZero();
    for (const PaperAgentDisturbance & d : forcing.agent_disturbances)
      addJointTorque(plant, data, d, t, q, v, tau);
    bool has_wrench = false;
    for (const PaperObjectDisturbance & d : forcing.object_disturbances)
    {
      const Vector6d w = objectWrench(plant, d, t, q, v);
      object_wrench_W = has_wrench ? Vector6d(object_wrench_W + w) : w;
      has_wrench = true;
    }
    return has_wrench;
  }
} // namespace coopmanip
