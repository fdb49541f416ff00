// The gravity-compensation baseline (mirror of coopmanip/control/gravity.py):
//   tau = g_i(q) + J_i^T P (J_Mi g_O + internal term)
#pragma once

#include "coopmanip/control/law_params.hpp"

namespace coopmanip
{
  namespace control
  {
    /// Python: GravityCompensation; theta_O is ctx.theta_O. Needs no desired trajectory.
    struct GravityCompensation
    {
      AgentContext ctx;
      GravityCompensationParams params;  ///< none

      explicit GravityCompensation(AgentContext ctx, GravityCompensationParams params = {});

      GravityCompensationData createData() const;
    };

    struct GravityCompensationData
    {
      explicit GravityCompensationData(const GravityCompensation & c);

      AgentObservation obs;
      GravityCompensationState state, rate;  ///< none (a static law)
      VectorXd tau;  ///< nv
      GravityCompensationOutputs out;
      ControllerStop stop;
      // scratch
      Vector6d g_O, tmp6;
      VectorXd tmp_k, tmp_tau;
      MatrixXd Jt;
    };

    /// Stateless: returns true.
    bool initialize(const GravityCompensation & c, GravityCompensationData & d, double t0,
                    const Eigen::Ref<const VectorXd> & q0, const Eigen::Ref<const VectorXd> & dq0);

    /// One control instant; never stops (returns true).
    bool step(const GravityCompensation & c, GravityCompensationData & d, double t,
              const Eigen::Ref<const VectorXd> & q, const Eigen::Ref<const VectorXd> & dq);
  } // namespace control
} // namespace coopmanip
