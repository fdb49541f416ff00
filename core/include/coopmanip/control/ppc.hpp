// The paper's prescribed-performance controller, per agent (mirror of
// coopmanip/control/ppc.py; errata 6-8 applied there and here).
//
//   e_s = x_O - x_d (angles wrapped),  xi = e / rho,  eps = ln((1 + xi)/(1 - xi)),  r = 2/(1 - xi^2)
//   v_r = -g_s J_O(eta_O)^-1 rho_s^-1 r_s eps_s,  e_v = v_O - v_r
//   u_i = -g_v J_Mi rho_v^-1 r_v eps_v,  tau_i = J_i^T u_i + N^T tau_0 (redundant arms)
//
// Funnels rho_k(t) = A_k exp(-l_k t) + rho_inf_k with A_k set by initialize().
#pragma once

#include "coopmanip/control/law_params.hpp"

namespace coopmanip
{
  namespace control
  {
    /// Agent controller description (Python: PPCController's immutable part): the context,
    /// the parameters (gains, theta_bar and the null-space posture, computed offline) and
    /// the funnels' decays and floors per task coordinate.
    struct PPCController
    {
      AgentContext ctx;
      PPCControllerParams params;
      VectorXd l_s, l_v, inf_s, inf_v;

      /// Refuses funnel counts other than the task dimension, invalid funnels, a missing
      /// posture for a redundant arm and a context without a desired trajectory
      /// (std::invalid_argument, as the Python constructor's InputError).
      PPCController(AgentContext ctx, PPCControllerParams params);

      PPCControllerData createData() const;
    };

    struct PPCControllerData
    {
      explicit PPCControllerData(const PPCController & c);

      AgentObservation obs;
      RedundancyData redundancy;
      // state
      bool initialized = false;
      VectorXd A_s, A_v;
      PPCControllerState state, rate;  ///< none (a static law)
      // outputs
      VectorXd tau;  ///< nv
      PPCControllerOutputs out;
      ControllerStop stop;
      // scratch
      Vector3d eta_O;
      VectorXd v_O, ratio, xi, eps, r, a, rho0, tmp_k;
      MatrixXd Ji, J_M, Jt;
    };

    /// Pose error (pose_error): e_s (task coordinates of [p_O - p_d; wrap(eta_O - eta_d)])
    /// and eta_O = rpy(R_O).
    void poseError(const TaskSpace & task, const Vector3d & p_O, const Matrix3d & R_O, const Vector3d & p_d,
                   const Vector3d & eta_d, VectorXd & e_s, Vector3d & eta_O);

    /// A_s, A_v from the first reading; false (FunnelViolation in d.stop) when an initial
    /// error is not strictly inside its funnel or the pitch condition fails.
    bool initialize(const PPCController & c, PPCControllerData & d, double t0,
                    const Eigen::Ref<const VectorXd> & q0, const Eigen::Ref<const VectorXd> & dq0);

    /// One control instant (PPCController.__call__); false when a funnel is left (d.stop).
    /// Throws std::logic_error before initialize().
    bool step(const PPCController & c, PPCControllerData & d, double t,
              const Eigen::Ref<const VectorXd> & q, const Eigen::Ref<const VectorXd> & dq);
  } // namespace control
} // namespace coopmanip
