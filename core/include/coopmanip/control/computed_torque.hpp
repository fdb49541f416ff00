// The computed-torque baseline (mirror of coopmanip/control/computed_torque.py):
//   e = [p_O - p_d; -2 e_eps],  a = a_d - K_d (v_O - v_d) - K_p e
//   u = P J_Mi (M_O a + C_O v_O + g_O) + M_i (J_Oi a + Jdot_Oi v_O) + C_i J_Oi v_O + g_i
//   tau = J_i^T u
#pragma once

#include "coopmanip/control/law_params.hpp"

namespace coopmanip
{
  namespace control
  {
    /// Exact-model computed torque for square arms (Python: ComputedTorque); theta_O is
    /// ctx.theta_O.
    struct ComputedTorque
    {
      AgentContext ctx;
      ComputedTorqueParams params;  ///< K_p, K_d: PD gains on the object pose error, [lin; ang]

      ComputedTorque(AgentContext ctx, ComputedTorqueParams params);

      ComputedTorqueData createData() const;
    };

    struct ComputedTorqueData
    {
      explicit ComputedTorqueData(const ComputedTorque & c);

      AgentObservation obs;
      QuaternionTrack zO, zd;
      ComputedTorqueState state, rate;  ///< none (a static law)
      // outputs
      VectorXd tau;  ///< nv
      ComputedTorqueOutputs out;
      ControllerStop stop;
      // scratch
      Vector6d a, f_O, tmp6;
      Matrix6d M_O, C_O;
      VectorXd v_i, a_i, tmp_k;
    };

    /// Restart the quaternion tracks; returns true.
    bool initialize(const ComputedTorque & c, ComputedTorqueData & d, double t0,
                    const Eigen::Ref<const VectorXd> & q0, const Eigen::Ref<const VectorXd> & dq0);

    /// One control instant; false at a singular configuration (d.stop).
    bool step(const ComputedTorque & c, ComputedTorqueData & d, double t,
              const Eigen::Ref<const VectorXd> & q, const Eigen::Ref<const VectorXd> & dq);
  } // namespace control
} // namespace coopmanip
