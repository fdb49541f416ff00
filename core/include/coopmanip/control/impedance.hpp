// The decentralized Cartesian impedance baseline (mirror of coopmanip/control/impedance.py,
// whose docstring has the law):
//   X_WEd = X_WOd X_OE,  v_Ed = [pdot_d + omega_d x (p_Ed - p_d); omega_d]
//   e = [p_Ed - p_E; log3(R_Ed R_E^T)],  w = K e + D (v_Ed - J qdot)
//   u = P (w + J_Mi g_O + internal term),  tau = g_i(q) + J^T u
#pragma once

#include "coopmanip/control/law_params.hpp"

namespace coopmanip
{
  namespace control
  {
    /// Python: ImpedanceController; theta_O is ctx.theta_O (the nominal object).
    struct ImpedanceController
    {
      AgentContext ctx;
      ImpedanceControllerParams params;  ///< K, D: stiffness and damping, [lin; ang] (world)
      SE3 X_OE;                ///< the end effector in the object frame (X_EO^-1)

      ImpedanceController(AgentContext ctx, ImpedanceControllerParams params);

      ImpedanceControllerData createData() const;
    };

    struct ImpedanceControllerData
    {
      explicit ImpedanceControllerData(const ImpedanceController & c);

      AgentObservation obs;
      ImpedanceControllerState state, rate;  ///< none (a static law)
      VectorXd tau;                ///< nv
      ImpedanceControllerOutputs out;
      ControllerStop stop;
      // scratch
      Vector6d w, v_Ed, v_E, g_O, tmp6;
      VectorXd tmp_k, tmp_tau;
      MatrixXd Jt;
    };

    /// Stateless: returns true.
    bool initialize(const ImpedanceController & c, ImpedanceControllerData & d, double t0,
                    const Eigen::Ref<const VectorXd> & q0, const Eigen::Ref<const VectorXd> & dq0);

    /// One control instant; never stops (returns true).
    bool step(const ImpedanceController & c, ImpedanceControllerData & d, double t,
              const Eigen::Ref<const VectorXd> & q, const Eigen::Ref<const VectorXd> & dq);
  } // namespace control
} // namespace coopmanip
