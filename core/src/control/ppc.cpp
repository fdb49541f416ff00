// Mirror of coopmanip/control/ppc.py (see include/coopmanip/control/ppc.hpp).
#include "coopmanip/control/ppc.hpp"

#include <cmath>

#include "coopmanip/disturbances.hpp"  // rpyFromMatrix

namespace coopmanip
{
  namespace control
  {
    PPCController::PPCController(AgentContext ctx_, PPCControllerParams params_)
    : ctx(std::move(ctx_))
    , params(std::move(params_))
    {
      const PPCControllerParams & gains = params;
      const int k = ctx.dim();
      if (static_cast<int>(gains.funnels_s.size()) != k || static_cast<int>(gains.funnels_v.size()) != k)
        throw std::invalid_argument(
          format("PPC: need %d pose and %d velocity funnels, one per task coordinate", k, k));
      if (!ctx.desired)
        throw std::invalid_argument(format("agent %d: the PPC controller needs a desired trajectory", ctx.index));
      for (const std::vector<Funnel> * fs : {&gains.funnels_s, &gains.funnels_v})
        for (const Funnel & f : *fs)
          if (!(f.decay > 0 && f.rho_inf > 0 && f.value >= 0))
            throw std::invalid_argument(
              "funnel: decay and rho_inf must be positive and value non-negative");
      if (ctx.arm.isRedundant() && gains.q_posture.size() != ctx.arm.nq())
        throw std::invalid_argument(format(
          "agent %d: the null-space posture q_posture needs %d entries", ctx.index, ctx.arm.nq()));
      l_s.resize(k);
      l_v.resize(k);
      inf_s.resize(k);
      inf_v.resize(k);
      for (int i = 0; i < k; ++i)
      {
        l_s[i] = gains.funnels_s[static_cast<std::size_t>(i)].decay;
        l_v[i] = gains.funnels_v[static_cast<std::size_t>(i)].decay;
        inf_s[i] = gains.funnels_s[static_cast<std::size_t>(i)].rho_inf;
        inf_v[i] = gains.funnels_v[static_cast<std::size_t>(i)].rho_inf;
      }
    }

    PPCControllerData PPCController::createData() const
    {
      return PPCControllerData(*this);
    }

    PPCControllerData::PPCControllerData(const PPCController & c)
    : obs(c.ctx)
    , redundancy(c.ctx.arm)
    {
      const int k = c.ctx.dim(), n = c.ctx.arm.nv();
      A_s = VectorXd::Zero(k);
      A_v = VectorXd::Zero(k);
      tau = VectorXd::Zero(n);
      for (VectorXd * x : {&out.e_s, &out.rho_s, &out.e_v, &out.rho_v, &out.v_r, &out.u, &v_O, &ratio, &xi, &eps, &r,
                           &a, &rho0, &tmp_k})
        *x = VectorXd::Zero(k);
      eta_O.setZero();
      Ji = MatrixXd::Zero(k, k);
      J_M = MatrixXd::Zero(k, k);
      Jt = MatrixXd::Zero(k, n);
    }

    void poseError(const TaskSpace & task, const Vector3d & p_O, const Matrix3d & R_O, const Vector3d & p_d,
                   const Vector3d & eta_d, VectorXd & e_s, Vector3d & eta_O)
    {
      eta_O = rpyFromMatrix(R_O);
      Vector6d e6;
      e6.head<3>() = p_O - p_d;
      for (int i = 0; i < 3; ++i)
        e6[3 + i] = wrapAngle(eta_O[i] - eta_d[i]);
      taskVec(task, e6, e_s);
    }

    namespace
    {
      /// transformed_error: xi = e/rho, eps = ln((1 + xi)/(1 - xi)), r = 2/(1 - xi^2).
      void transformedError(const VectorXd & e, const VectorXd & rho, VectorXd & xi, VectorXd & eps, VectorXd & r)
      {
        for (Eigen::Index i = 0; i < e.size(); ++i)
        {
          xi[i] = e[i] / rho[i];
          eps[i] = std::log((1.0 + xi[i]) / (1.0 - xi[i]));
          r[i] = 2.0 / (1.0 - xi[i] * xi[i]);
        }
      }

      /// reference_velocity: v_r = -g_s J_O(eta_O)^-1 rho^-1 r eps, J_O^-1 = diag(I3, T(eta_O))
      /// restricted to the task ((-g_s J^-1) @ a, as numpy groups it).
      void referenceVelocity(const PPCController & c, PPCControllerData & d, const VectorXd & e_s,
                             const VectorXd & rho_s, VectorXd & v_r)
      {
        const TaskSpace & P = c.ctx.arm.task;
        transformedError(e_s, rho_s, d.xi, d.eps, d.r);
        for (Eigen::Index i = 0; i < e_s.size(); ++i)
          d.a[i] = d.r[i] * d.eps[i] / rho_s[i];
        Matrix6d Ji6 = Matrix6d::Identity();
        Ji6.bottomRightCorner<3, 3>() = eulerRateMatrix(d.eta_O);
        taskMat(P, Ji6, d.Ji);
        d.Ji *= -c.params.g_s;
        v_r.noalias() = d.Ji * d.a;
      }

      /// np.argmax: the first maximum (a NaN counts as the maximum).
      int argmax(const VectorXd & x)
      {
        int best = 0;
        for (int i = 0; i < x.size(); ++i)
        {
          if (std::isnan(x[i]))
            return i;
          if (x[i] > x[best])
            best = i;
        }
        return best;
      }

      /// Observe, pose error and the task-coordinate twist (shared by initialize and step).
      void poseAndTwist(const PPCController & c, PPCControllerData & d, double t, const Eigen::Ref<const VectorXd> & q,
                        const Eigen::Ref<const VectorXd> & dq)
      {
        const TaskSpace & P = c.ctx.arm.task;
        observe(c.ctx, d.obs, t, q, dq);
        const DesiredState & ds = *d.obs.desired;
        poseError(P, d.obs.X_WO.translation(), d.obs.X_WO.rotation(), ds.p, ds.eta, d.out.e_s, d.eta_O);
        taskVec(P, d.obs.v_O, d.v_O);
      }
    } // namespace

    bool initialize(const PPCController & c, PPCControllerData & d, double t0, const Eigen::Ref<const VectorXd> & q0,
                    const Eigen::Ref<const VectorXd> & dq0)
    {
      const TaskSpace & P = c.ctx.arm.task;
      const PPCControllerParams & g = c.params;
      const int k = P.dim(), index = c.ctx.index;
      d.stop.clear();
      d.initialized = false;
      poseAndTwist(c, d, t0, q0, dq0);
      // _start
      const double n_s = d.out.e_s.norm();
      for (int i = 0; i < k; ++i)
        d.A_s[i] = g.funnels_s[static_cast<std::size_t>(i)].amplitude(d.out.e_s[i], n_s);
      d.rho0 = d.A_s + c.inf_s;
      // Within 1e-9 (relative) of the boundary counts as on it (kinematic round-off).
      const double on_edge = 1.0 - 1e-9;
      for (int i = 0; i < k; ++i)
      {
        const double e = d.out.e_s[i], r = d.rho0[i];
        if (!(std::abs(e) < r * on_edge))
        {
          const char * name = coordinateName(P, i);
          d.stop.kind = StopKind::InitialErrorOutside;
          d.stop.time = t0;
          d.stop.quantity = format("e_s[%s]", name);
          d.stop.value = std::abs(e) / r;
          d.stop.message = format(
            "agent %d: initial pose error e_s[%s] = %.6g is not strictly inside its funnel rho = %.6g "
            "(ratio %.4f); enlarge rho_s(0) for %s or start closer to the desired pose",
            index, name, e, r, std::abs(e) / r, name);
          return false;
        }
      }
      if (P.isSpatial())
      {
        int k_th = 0;
        while (P.rows[static_cast<std::size_t>(k_th)] != 4)
          ++k_th;
        const double reach = g.theta_bar + d.rho0[k_th];
        if (reach >= M_PI / 2)
        {
          d.stop.kind = StopKind::IllPosedPitch;
          d.stop.time = t0;
          d.stop.quantity = "theta_d";
          d.stop.value = reach;
          d.stop.message = format(
            "agent %d: PPC is ill-posed: max |theta_d| = %.4f rad plus rho_theta(0) = %.4f rad reaches pi/2 "
            "(J_O singular); keep the desired pitch below pi/2 - rho_theta(0) or use the adaptive quaternion "
            "controller",
            index, g.theta_bar, d.rho0[k_th]);
          return false;
        }
      }
      referenceVelocity(c, d, d.out.e_s, d.rho0, d.out.v_r);
      d.out.e_v = d.v_O - d.out.v_r;
      const double n_v = d.out.e_v.norm();
      for (int i = 0; i < k; ++i)
        d.A_v[i] = g.funnels_v[static_cast<std::size_t>(i)].amplitude(d.out.e_v[i], n_v);
      d.rho0 = d.A_v + c.inf_v;
      for (int i = 0; i < k; ++i)
      {
        const double e = d.out.e_v[i], r = d.rho0[i];
        if (!(std::abs(e) < r * on_edge))
        {
          const char * name = coordinateName(P, i);
          d.stop.kind = StopKind::InitialErrorOutside;
          d.stop.time = t0;
          d.stop.quantity = format("e_v[%s]", name);
          d.stop.value = std::abs(e) / r;
          d.stop.message = format(
            "agent %d: initial velocity error e_v[%s] = %.6g is not strictly inside its funnel rho = %.6g "
            "(ratio %.4f); enlarge rho_v(0) for %s",
            index, name, e, r, std::abs(e) / r, name);
          return false;
        }
      }
      d.initialized = true;
      return true;
    }

    bool step(const PPCController & c, PPCControllerData & d, double t, const Eigen::Ref<const VectorXd> & q,
              const Eigen::Ref<const VectorXd> & dq)
    {
      const AgentContext & ctx = c.ctx;
      const ArmModel & arm = ctx.arm;
      const TaskSpace & P = arm.task;
      const PPCControllerParams & g = c.params;
      const int k = P.dim();
      if (!d.initialized)
        throw std::logic_error("PPCController: call initialize(t0, q0, dq0) before using the funnels");
      d.stop.clear();
      // rho(t) = A exp(-l t) + rho_inf
      for (int i = 0; i < k; ++i)
      {
        d.out.rho_s[i] = d.A_s[i] * std::exp(-c.l_s[i] * t) + c.inf_s[i];
        d.out.rho_v[i] = d.A_v[i] * std::exp(-c.l_v[i] * t) + c.inf_v[i];
      }
      poseAndTwist(c, d, t, q, dq);
      for (int i = 0; i < k; ++i)
        d.ratio[i] = std::abs(d.out.e_s[i]) / d.out.rho_s[i];
      if ((d.ratio.array() >= 1.0).any())
      {
        const int i = argmax(d.ratio);
        const char * name = coordinateName(P, i);
        d.stop.kind = StopKind::FunnelLeft;
        d.stop.time = t;
        d.stop.quantity = format("e_s[%s]", name);
        d.stop.value = d.ratio[i];
        d.stop.message = format("agent %d: pose error e_s[%s] left its funnel at t = %.4f s (|e|/rho = %.4f)",
                                ctx.index, name, t, d.ratio[i]);
        return false;
      }
      referenceVelocity(c, d, d.out.e_s, d.out.rho_s, d.out.v_r);
      d.out.e_v = d.v_O - d.out.v_r;
      for (int i = 0; i < k; ++i)
        d.ratio[i] = std::abs(d.out.e_v[i]) / d.out.rho_v[i];
      if ((d.ratio.array() >= 1.0).any())
      {
        const int i = argmax(d.ratio);
        const char * name = coordinateName(P, i);
        d.stop.kind = StopKind::FunnelLeft;
        d.stop.time = t;
        d.stop.quantity = format("e_v[%s]", name);
        d.stop.value = d.ratio[i];
        d.stop.message = format("agent %d: velocity error e_v[%s] left its funnel at t = %.4f s (|e|/rho = %.4f)",
                                ctx.index, name, t, d.ratio[i]);
        return false;
      }
      // u = -g_v J_M rho_v^-1 r_v eps_v  ((-g_v J_M) @ a, as numpy groups it)
      transformedError(d.out.e_v, d.out.rho_v, d.xi, d.eps, d.r);
      for (int i = 0; i < k; ++i)
        d.a[i] = d.r[i] * d.eps[i] / d.out.rho_v[i];
      taskMat(P, d.obs.J_M, d.J_M);
      d.J_M *= -g.g_v;
      d.out.u.noalias() = d.J_M * d.a;
      if (d.obs.has_internal)
      {
        taskVec(P, d.obs.internal, d.tmp_k);
        d.out.u += d.tmp_k;
      }
      P.rowsOf(d.obs.J, d.Jt);
      d.tau.noalias() = d.Jt.transpose() * d.out.u;
      if (arm.isRedundant())
        d.tau += redundancyTorque(arm, d.redundancy, d.Jt, d.obs.q, d.obs.dq, g.k_posture, g.k_damping, g.q_posture);
      return true;
    }
  } // namespace control
} // namespace coopmanip
