// Mirror of coopmanip/control/gravity.py (see include/coopmanip/control/gravity.hpp).
#include "coopmanip/control/gravity.hpp"

namespace coopmanip
{
  namespace control
  {
    GravityCompensation::GravityCompensation(AgentContext ctx_, GravityCompensationParams params_)
    : ctx(std::move(ctx_))
    , params(params_)
    {
    }

    GravityCompensationData GravityCompensation::createData() const
    {
      return GravityCompensationData(*this);
    }

    GravityCompensationData::GravityCompensationData(const GravityCompensation & c)
    : obs(c.ctx)
    , tau(VectorXd::Zero(c.ctx.arm.nv()))
    , g_O(Vector6d::Zero())
    , tmp6(Vector6d::Zero())
    {
      out.u = VectorXd::Zero(c.ctx.dim());
      Jt = MatrixXd::Zero(c.ctx.dim(), c.ctx.arm.nv());
      tmp_k = VectorXd::Zero(c.ctx.dim());
      tmp_tau = VectorXd::Zero(c.ctx.arm.nv());
    }

    bool initialize(const GravityCompensation &, GravityCompensationData & d, double, const Eigen::Ref<const VectorXd> &,
                    const Eigen::Ref<const VectorXd> &)
    {
      d.stop.clear();
      return true;
    }

    bool step(const GravityCompensation & c, GravityCompensationData & d, double t,
              const Eigen::Ref<const VectorXd> & q, const Eigen::Ref<const VectorXd> & dq)
    {
      const AgentContext & ctx = c.ctx;
      const TaskSpace & P = ctx.arm.task;
      d.stop.clear();
      AgentObservation & o = d.obs;
      observe(ctx, o, t, q, dq);
      d.g_O = objectGravity(ctx.theta_O, o.X_WO.rotation(), ctx.gravity_W);
      d.tmp6.noalias() = o.J_M * d.g_O;
      taskVec(P, d.tmp6, d.out.u);
      gravityPlusTaskTorque(ctx, o, d);
      return true;
    }
  } // namespace control
} // namespace coopmanip
