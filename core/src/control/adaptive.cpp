// Mirror of coopmanip/control/adaptive.py (see include/coopmanip/control/adaptive.hpp).
#include "coopmanip/control/adaptive.hpp"

#include <cmath>

namespace coopmanip
{
  namespace control
  {
    AdaptiveController::AdaptiveController(AgentContext ctx_, AdaptiveControllerParams params_)
    : ctx(std::move(ctx_))
    , params(std::move(params_))
    {
      const ArmModel & arm = ctx.arm;
      const AdaptiveControllerParams & p = params;
      const int k = arm.task.dim();
      if (arm.isRedundant())
        throw std::invalid_argument(format(
          "agent %d (%s, %d joints for a %d-D task): the adaptive law assumes square Jacobians J_i; use the "
          "PPC or computed-torque controller for redundant arms",
          ctx.index, arm.name.c_str(), arm.nv(), k));
      if (!ctx.desired)
        throw std::invalid_argument(
          format("agent %d: the adaptive controller needs a desired trajectory", ctx.index));
      if (p.theta_i0.size() != arm.nparams())
        throw std::invalid_argument(format(
          "agent %d: theta_i0 has %ld entries, the arm has %d parameters", ctx.index, long(p.theta_i0.size()),
          arm.nparams()));
      if (p.K_v.size() != k)
        throw std::invalid_argument(format("agent %d: K_v needs %d entries (one per task coordinate)", ctx.index, k));
      const int boxes = int(p.has_projection_lo_i) + int(p.has_projection_hi_i) + int(p.has_projection_lo_O)
                        + int(p.has_projection_hi_O);
      if (boxes != 0 && boxes != 4)
        throw std::invalid_argument(
          format("agent %d: the projection needs all four bounds (theta_i and theta_O, lower and upper) or none",
                 ctx.index));
      has_projection = boxes == 4;
      if (has_projection && (p.projection_lo_i.size() != arm.nparams() || p.projection_hi_i.size() != arm.nparams()))
        throw std::invalid_argument(format(
          "agent %d: projection boxes need %d (theta_i) and 10 (theta_O) bounds", ctx.index, arm.nparams()));
    }

    AdaptiveControllerData AdaptiveController::createData() const
    {
      return AdaptiveControllerData(*this);
    }

    AdaptiveControllerData::AdaptiveControllerData(const AdaptiveController & c)
    : obs(c.ctx)
    , regressor(c.ctx.arm)
    {
      const int k = c.ctx.dim(), n = c.ctx.arm.nv(), p = c.ctx.arm.nparams();
      const int kd = c.params.has_delta_paper ? k : 0;
      state.theta_i = c.params.theta_i0;
      state.theta_O = c.params.theta_O0;
      state.d_i = VectorXd::Zero(kd);
      state.d_O = VectorXd::Zero(kd);
      rate.theta_i = VectorXd::Zero(p);
      rate.theta_O.setZero();
      rate.d_i = VectorXd::Zero(kd);
      rate.d_O = VectorXd::Zero(kd);
      tau = VectorXd::Zero(n);
      out.e_p.setZero();
      out.e_zeta.setZero();
      out.e_vf = VectorXd::Zero(k);
      out.u = VectorXd::Zero(k);
      out.theta_hat = VectorXd::Zero(p);
      out.theta_O_hat.setZero();
      out.d_hat = VectorXd::Zero(kd);
      out.d_O_hat = VectorXd::Zero(kd);
      e6.setZero();
      v_f.setZero();
      vd_f.setZero();
      tmp6.setZero();
      v_ri = VectorXd::Zero(k);
      a_ri = VectorXd::Zero(k);
      bracket = VectorXd::Zero(k);
      w = VectorXd::Zero(k);
      delta_i = VectorXd::Zero(kd);
      delta_O = VectorXd::Zero(kd);
      tmp_k = VectorXd::Zero(k);
      tmp_k2 = VectorXd::Zero(k);
      Ytheta = VectorXd::Zero(n);
      Jiw = VectorXd::Zero(n);
      tmp6b.setZero();
      Y_O6.setZero();
      Y_O = MatrixXd::Zero(k, 10);
      J_M = MatrixXd::Zero(k, k);
      J_Oi = MatrixXd::Zero(k, k);
      Jt = MatrixXd::Zero(k, n);
      initialize(c, *this, 0.0, VectorXd::Zero(c.ctx.arm.nq()), VectorXd::Zero(n));
    }

    void projectState(const AdaptiveController & c, AdaptiveControllerData & d)
    {
      // np.clip = min(max(x, lo), hi)
      if (!c.has_projection)
        return;
      const AdaptiveControllerParams & g = c.params;
      d.state.theta_i = d.state.theta_i.cwiseMax(g.projection_lo_i).cwiseMin(g.projection_hi_i);
      d.state.theta_O = d.state.theta_O.cwiseMax(g.projection_lo_O).cwiseMin(g.projection_hi_O);
    }

    void stateSet(const AdaptiveController & c, AdaptiveControllerData & d, bool project)
    {
      d.has_pending = false;
      if (project)
        projectState(c, d);
    }

    bool initialize(const AdaptiveController & c, AdaptiveControllerData & d, double /*t0*/,
                    const Eigen::Ref<const VectorXd> & /*q0*/, const Eigen::Ref<const VectorXd> & /*dq0*/)
    {
      d.state.theta_i = c.params.theta_i0;
      d.state.theta_O = c.params.theta_O0;
      d.state.d_i.setZero();
      d.state.d_O.setZero();
      d.zO.reset();
      d.zd.reset();
      d.has_pending = false;
      d.stop.clear();
      return true;
    }

    namespace
    {
      /// AdaptiveController._integrate: x(t_k+1) = x(t_k) + (t_k+1 - t_k) xdot(t_k), then
      /// the optional boxes (np.clip = min(max(x, lo), hi)).
      void integrate(const AdaptiveController & c, AdaptiveControllerData & d, double t)
      {
        if (!d.has_pending)
          return;
        const double h = t - d.pending_t;
        d.state.theta_i += h * d.rate.theta_i;
        d.state.theta_O += h * d.rate.theta_O;
        d.state.d_i += h * d.rate.d_i;
        d.state.d_O += h * d.rate.d_O;
        projectState(c, d);
      }
    } // namespace

    namespace
    {
      /// reference_velocity: the quaternion tracks, (e6, v_f, vdot_f, e_zeta), then the task-space
      /// references e_vf, v_ri = J_Oi v_f, a_ri = J_Oi vdot_f + Jdot_Oi v_f.
      void references(const AdaptiveController & c, AdaptiveControllerData & d)
      {
        const TaskSpace & P = c.ctx.arm.task;
        const AdaptiveControllerParams & g = c.params;
        const AgentObservation & o = d.obs;
        const DesiredState & ds = *o.desired;
        const Vector4d & z_d = d.zd.update(ds.quat);
        const Vector4d zO_new = quatFromMatrix(o.X_WO.rotation());
        const Vector4d & z_O = (!d.zO.set && g.quaternion_sign == AdaptiveQuaternionSign::Nearest)
                                 ? d.zO.update(zO_new, &z_d)
                                 : d.zO.update(zO_new);
        d.out.e_zeta = quaternionError(z_d, z_O);
        d.out.e_p = o.X_WO.translation() - ds.p;
        const Vector3d omega_O = o.v_O.tail<3>();
        const Vector4d e_rate = quaternionErrorRate(d.out.e_zeta, omega_O, ds.v.tail<3>());
        Vector3d s, sd;
        if (g.error == AdaptiveError::Quaternion)
        {
          s = d.out.e_zeta.tail<3>();
          sd = e_rate.tail<3>();
        }
        else
        {
          s = d.out.e_zeta[0] * d.out.e_zeta.tail<3>();
          sd = e_rate[0] * d.out.e_zeta.tail<3>() + d.out.e_zeta[0] * e_rate.tail<3>();
        }
        d.v_f.head<3>() = ds.v.head<3>() - g.k_p.cwiseProduct(d.out.e_p);
        d.v_f.tail<3>() = ds.v.tail<3>() + g.k_zeta.cwiseProduct(s);
        const Vector3d dv_lin = o.v_O.head<3>() - ds.v.head<3>();
        d.vd_f.head<3>() = ds.a.head<3>() - g.k_p.cwiseProduct(dv_lin);
        d.vd_f.tail<3>() = ds.a.tail<3>() + g.k_zeta.cwiseProduct(sd);
        d.e6.head<3>() = d.out.e_p;
        d.e6.tail<3>() = -s;
        d.tmp6 = o.v_O - d.v_f;
        taskVec(P, d.tmp6, d.out.e_vf);
        d.tmp6.noalias() = o.J_O * d.v_f;
        taskVec(P, d.tmp6, d.v_ri);
        d.tmp6.noalias() = o.J_O * d.vd_f;
        d.tmp6b.noalias() = o.J_O_dot * d.v_f;
        d.tmp6 += d.tmp6b;
        taskVec(P, d.tmp6, d.a_ri);
      }

      /// Y_i (its factors, rg.fused, or formed), Y_O and the disturbance regressors' diagonals;
      /// false at a singular configuration (d.stop).
      bool regressors(const AdaptiveController & c, AdaptiveControllerData & d, double t)
      {
        const ArmModel & arm = c.ctx.arm;
        const TaskSpace & P = arm.task;
        const AdaptiveControllerParams & g = c.params;
        AgentObservation & o = d.obs;
        P.rowsOf(o.J, d.Jt);
        try
        {
          // Y_i = J^-T Y_SL, kept as its factors (rg.fused) or formed (rg.Y_task)
          taskRegressorTerms(arm, o.arm_data, d.regressor, d.Jt, o.q, o.dq, d.v_ri, d.a_ri);
        }
        catch (const SingularConfigurationError & e)
        {
          singularStop(d.stop, t, e, d.Jt);
          return false;
        }
        const Matrix3d & R = o.X_WO.rotation();
        objectRegressor(R, o.v_O, d.v_f, d.vd_f, c.ctx.gravity_W, d.Y_O6);
        for (int r = 0; r < P.dim(); ++r)
          d.Y_O.row(r) = d.Y_O6.row(P.rows[static_cast<std::size_t>(r)]);
        if (g.has_delta_paper)
        {
          paperDeltaAgent(t, o.q, o.dq, g.delta_paper[0], g.delta_paper[1], d.delta_i);
          const double xn = objectPoseNorm(P, o.X_WO.translation(), R, o.v_O, g.delta_object_norm);
          taskVec(P, o.v_O, d.tmp_k);
          const double sO = xn * std::sin(g.delta_paper[2] * t + g.delta_paper[3]);
          d.delta_O = (sO + d.tmp_k.array()).matrix();
        }
        return true;
      }

      /// bracket = -e + Y_O theta_O + delta_O d_O - K_v e_vf; u = Y_i theta_i + delta_i d_i +
      /// J_M bracket (+ internal); tau = J^T u; the estimates as outputs.
      void command(const AdaptiveController & c, AdaptiveControllerData & d)
      {
        const TaskSpace & P = c.ctx.arm.task;
        const AdaptiveControllerParams & g = c.params;
        const AgentObservation & o = d.obs;
        const TaskRegressorData & rg = d.regressor;
        taskMat(P, o.J_M, d.J_M);
        taskMat(P, o.J_O, d.J_Oi);
        taskVec(P, d.e6, d.tmp_k);
        d.bracket = -d.tmp_k;
        d.tmp_k2.noalias() = d.Y_O * d.state.theta_O;
        d.bracket += d.tmp_k2;
        if (g.has_delta_paper)
          d.bracket += d.delta_O.cwiseProduct(d.state.d_O);
        d.bracket -= g.K_v.cwiseProduct(d.out.e_vf);
        if (rg.fused)
        {
          d.Ytheta.noalias() = rg.Y * d.state.theta_i;
          d.out.u.noalias() = rg.J_inv.transpose() * d.Ytheta;
        }
        else
          d.out.u.noalias() = rg.Y_task * d.state.theta_i;
        if (g.has_delta_paper)
          d.out.u += d.delta_i.cwiseProduct(d.state.d_i);
        d.tmp_k.noalias() = d.J_M * d.bracket;
        d.out.u += d.tmp_k;
        if (o.has_internal)
        {
          taskVec(P, o.internal, d.tmp_k);
          d.out.u += d.tmp_k;
        }
        d.tau.noalias() = d.Jt.transpose() * d.out.u;
        d.out.theta_hat = d.state.theta_i;
        d.out.theta_O_hat = d.state.theta_O;
        d.out.d_hat = d.state.d_i;
        d.out.d_O_hat = d.state.d_O;
      }

      /// The estimates' derivatives at t_k (integrated at the next call).
      void rates(const AdaptiveController & c, AdaptiveControllerData & d)
      {
        const AdaptiveControllerParams & g = c.params;
        const TaskRegressorData & rg = d.regressor;
        d.w.noalias() = d.J_Oi * d.out.e_vf;
        if (rg.fused)
        {
          d.Jiw.noalias() = rg.J_inv * d.w;
          d.rate.theta_i.noalias() = rg.Y.transpose() * d.Jiw;
        }
        else
          d.rate.theta_i.noalias() = rg.Y_task.transpose() * d.w;
        d.rate.theta_i *= -g.gamma_i;
        d.rate.theta_O.noalias() = d.Y_O.transpose() * d.out.e_vf;
        d.rate.theta_O *= -g.gamma_O;
        if (g.has_delta_paper)
        {
          d.rate.d_i = (-g.beta_i) * d.delta_i.cwiseProduct(d.w);
          d.rate.d_O = (-g.beta_O) * d.delta_O.cwiseProduct(d.out.e_vf);
        }
      }
    } // namespace

    bool step(const AdaptiveController & c, AdaptiveControllerData & d, double t,
              const Eigen::Ref<const VectorXd> & q, const Eigen::Ref<const VectorXd> & dq)
    {
      d.stop.clear();
      // Python integrates first, then observes; the observation does not depend on the
      // estimates, and observing first leaves the state untouched when t is refused.
      observe(c.ctx, d.obs, t, q, dq);
      integrate(c, d, t);
      references(c, d);
      if (!regressors(c, d, t))
        return false;
      command(c, d);
      rates(c, d);
      d.pending_t = t;
      d.has_pending = true;
      return true;
    }
  } // namespace control
} // namespace coopmanip
