// Mirror of coopmanip/sim/runner.py: simulate (see include/coopmanip/loop.hpp).
// Its own translation unit: it instantiates the laws' visits (generic over control::Laws) but no Pinocchio
// algorithm (every Pinocchio call goes through plant.cpp / integrate.cpp / the laws).
#include "coopmanip/loop.hpp"
#include "loop_detail.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <type_traits>

namespace coopmanip
{
  namespace
  {
    using control::format;

    /// The traits of the law `law` is (a const reference to a law of control::Laws).
    template<typename LawRef>
    using TraitsOf = control::LawTraits<std::decay_t<LawRef>>;

    void keepMax(double & m, double r)
    {
      if (!std::isnan(r))
        m = std::isnan(m) ? r : std::max(m, r);
    }

    const ArmModel & lawArm(const AgentLaw & law)
    {
      return std::visit([](const auto & l) -> const ArmModel & { return l.ctx.arm; }, law);
    }

    const char * modeName(FailureMode m)
    {
      return m == FailureMode::Limp ? "limp" : "release";
    }

    /// A law's stop (or any event) as a LoopEvent, not recorded.
    LoopEvent makeEvent(double time, const char * kind, std::string message, int agent = -1,
                        bool has_value = false, double value = 0.0, std::string quantity = std::string())
    {
      LoopEvent e;
      e.time = time;
      e.kind = kind;
      e.message = std::move(message);
      e.agent = agent;
      e.has_value = has_value;
      e.value = value;
      e.quantity = std::move(quantity);
      return e;
    }
  } // namespace

  namespace detail
  {
    void addEvent(LoopData & d, double time, const char * kind, std::string message, int agent, bool has_value,
                  double value, std::string quantity)
    {
      d.events.push_back(makeEvent(time, kind, std::move(message), agent, has_value, value, std::move(quantity)));
    }

    /// EventLog.non_finite.
    void nonFinite(LoopData & d, double t, const char * detail)
    {
      std::string msg = format("non-finite plant state at t = %.4f s", t);
      if (detail != nullptr && detail[0] != '\0')
      {
        msg += " (";
        msg += detail;
        msg += ")";
      }
      addEvent(d, t, "non_finite", std::move(msg));
      d.status = LoopStatus::Diverged;
    }

  } // namespace detail

  namespace
  {
    using detail::addEvent;

    /// Sensors.read for agent i at control instant c: into agent.qm, agent.dqm.
    void readSensors(const LoopModel & m, LoopData & d, int i, long c)
    {
      const LoopSensors & s = m.settings.sensors;
      LoopAgent & a = *d.agents[static_cast<std::size_t>(i)];
      const std::size_t ii = static_cast<std::size_t>(i);
      const int nq = m.plant.arms[ii].nq(), nv = m.plant.arms[ii].nv();
      a.qm = d.q.segment(m.plant.q_start[ii], nq);
      a.dqm = d.v.segment(m.plant.v_start[ii], nv);
      if (s.noise_q || s.noise_dq)
      {
        const long r = c - d.noise_first;
        if (r < 0 || r >= static_cast<long>(d.noise.rows()))
          throw std::out_of_range(format(
            "Loop: sensor noise for control instant %ld was not provided (set_noise covers %ld..%ld)", c,
            d.noise_first, d.noise_first + static_cast<long>(d.noise.rows()) - 1));
        const int off = m.noise_offset[ii];
        if (s.noise_q)
          a.qm += d.noise.row(r).segment(off, nq).transpose();
        if (s.noise_dq)
          a.dqm += d.noise.row(r).segment(off + nq, nv).transpose();
      }
      if (s.encoder_resolution > 0)
      {
        const double res = s.encoder_resolution;
        for (int j = 0; j < nq; ++j)
          a.qm[j] = std::nearbyint(a.qm[j] / res) * res;  // np.round: half to even
      }
      if (s.delay_samples == 1)
      {
        if (a.has_prev)
        {
          // Hand over the previous reading, keep this one for the next instant.
          a.qm.swap(a.prev_q);
          a.dqm.swap(a.prev_dq);
        }
        else
        {
          a.prev_q = a.qm;
          a.prev_dq = a.dqm;
          a.has_prev = true;
        }
      }
    }

    /// The event of a law's stop at t (AgentBank._command's exceptions).
    LoopEvent lawStopEvent(const control::ControllerStop & stop, int i, double t)
    {
      if (stop.kind == control::StopKind::SingularConfiguration)
        return makeEvent(t, "singular_configuration", format("agent %d: %s at t = %.4f s", i, stop.message.c_str(), t),
                         i);
      return makeEvent(stop.time, "controller_stop", stop.message, i, true, stop.value, stop.quantity);
    }

    /// The event of a non-finite command at t.
    LoopEvent nonFiniteCommandEvent(int i, double t)
    {
      return makeEvent(t, "controller_stop", format("agent %d: non-finite torque command at t = %.4f s", i, t), i,
                       false, 0.0, "tau_cmd");
    }

    /// Agent i's command a.tau_cmd (finite): counted (`record`), saturated and held (AgentBank._hold).
    void holdCommand(const LoopModel & m, LoopData & d, int i, bool record)
    {
      const LoopSettings & s = m.settings;
      LoopAgent & a = *d.agents[static_cast<std::size_t>(i)];
      const VectorXd & lim = s.torque_limits[static_cast<std::size_t>(i)];
      if (record)
      {
        a.has_internals = true;
        ++a.calls;
        a.tau_cmd_peak = a.tau_cmd_peak.cwiseMax(a.tau_cmd.cwiseAbs());
        a.saturated += static_cast<long>((a.tau_cmd.array().abs() > lim.array()).count());
      }
      if (s.saturate)
        a.tau = a.tau_cmd.cwiseMax(-lim).cwiseMin(lim);  // np.clip
      else
        a.tau = a.tau_cmd;
      d.forcing.tau_held.segment(m.plant.v_start[static_cast<std::size_t>(i)], a.tau.size()) = a.tau;
    }

    /// One working agent's law on its reading (a.qm, a.dqm): (start: initialize,) compute,
    /// saturate, apply (AgentBank._command and _hold). `record`: the call counts (statistics
    /// and logged internals; a continuous-time stage does not). False on a stop, whose event
    /// is left in d.stage_stop, not recorded.
    bool callAgent(const LoopModel & m, LoopData & d, int i, double t, bool start, bool record)
    {
      LoopAgent & a = *d.agents[static_cast<std::size_t>(i)];
      const control::ControllerStop * stop = nullptr;
      bool finite = true;
      std::visit(
        [&](const auto & law) {
          typedef TraitsOf<decltype(law)> Traits;
          typename Traits::Data & ld = std::get<typename Traits::Data>(a.law_data);
          if (start && !control::initialize(law, ld, t, a.qm, a.dqm))
          {
            stop = &ld.stop;
            return;
          }
          if (!control::step(law, ld, t, a.qm, a.dqm))
          {
            stop = &ld.stop;
            return;
          }
          if (!ld.tau.allFinite())
          {
            finite = false;
            return;
          }
          a.tau_cmd = ld.tau;
          if (!record)
            return;
          double rs, rv;
          Traits::funnelRatios(ld.out, rs, rv);
          keepMax(a.funnel_ratio_max, rs);
          keepMax(a.velocity_funnel_ratio_max, rv);
          double * o = a.internals.data();
          Traits::visitOutputs(ld.out, [&](const char *, const double * x, Eigen::Index n) {
            std::copy(x, x + n, o);
            o += n;
          });
        },
        m.agents[static_cast<std::size_t>(i)]);
      if (stop != nullptr)
      {
        d.stage_stop = lawStopEvent(*stop, i, t);
        return false;
      }
      if (!finite)
      {
        d.stage_stop = nonFiniteCommandEvent(i, t);
        return false;
      }
      holdCommand(m, d, i, record);
      return true;
    }

    /// External agents at control step k: the first visit reads every working agent's sensors and
    /// pauses (false, d.awaiting); the next, once every working agent's command is given, goes on.
    bool externalControl(const LoopModel & m, LoopData & d, long k)
    {
      if (!d.awaiting)
      {
        const long c = k / m.settings.control_every;
        for (int i = 0; i < m.nAgents(); ++i)
        {
          d.commanded[static_cast<std::size_t>(i)] = false;
          if (!d.agents[static_cast<std::size_t>(i)]->failed)
            readSensors(m, d, i, c);
        }
        d.awaiting = true;
        return false;
      }
      for (int i = 0; i < m.nAgents(); ++i)
        if (!d.agents[static_cast<std::size_t>(i)]->failed && !d.commanded[static_cast<std::size_t>(i)])
          throw std::logic_error(format("Loop: agent %d has no command for step %ld (set_command)", i, k));
      d.awaiting = false;
      return true;
    }

    /// AgentBank.control: false when a law stopped the run (event recorded).
    bool controlAgents(const LoopModel & m, LoopData & d, double t, long k)
    {
      const long c = k / m.settings.control_every;
      for (int i = 0; i < m.nAgents(); ++i)
      {
        if (d.agents[static_cast<std::size_t>(i)]->failed)
          continue;
        readSensors(m, d, i, c);
        if (!callAgent(m, d, i, t, k == 0, true))
        {
          d.events.push_back(d.stage_stop);
          d.status = LoopStatus::Stopped;
          return false;
        }
      }
      return true;
    }

    // --- the laws' continuous states (law_state / rate / set_law_state of coopmanip.control.base) ---

    /// Copy the blocks of `state` to x (to_x) or x into them, in the order of the law's state.
    template<typename Traits>
    void copyState(typename Traits::State & state, double * x, bool to_x)
    {
      Traits::visitState(state, [&](const char *, double * block, Eigen::Index n) {
        if (to_x)
          std::copy(block, block + n, x);
        else
          std::copy(x, x + n, block);
        x += n;
      });
    }

    template<typename F>
    void visitLaw(const LoopModel & m, LoopData & d, int i, F && f)
    {
      LoopAgent & a = *d.agents[static_cast<std::size_t>(i)];
      std::visit(
        [&](const auto & law) { f(law, std::get<typename TraitsOf<decltype(law)>::Data>(a.law_data)); },
        m.agents[static_cast<std::size_t>(i)]);
    }

    /// Agent i's law takes x as its state (no step pending); `project`: an accepted point.
    void setState(const LoopModel & m, LoopData & d, int i, const double * x, bool project)
    {
      visitLaw(m, d, i, [&](const auto & law, auto & ld) {
        copyState<TraitsOf<decltype(law)>>(ld.state, const_cast<double *>(x), false);
        control::stateSet(law, ld, project);
      });
    }
  } // namespace

  namespace detail
  {
    Eigen::Index lawStateSize(const LoopModel & m, LoopData & d, int i)
    {
      Eigen::Index n = 0;
      visitLaw(m, d, i, [&](const auto & law, auto & ld) {
        TraitsOf<decltype(law)>::visitState(ld.state, [&](const char *, double *, Eigen::Index k) { n += k; });
      });
      return n;
    }

    void getLawState(const LoopModel & m, LoopData & d, int i, double * x)
    {
      visitLaw(m, d, i, [&](const auto & law, auto & ld) { copyState<TraitsOf<decltype(law)>>(ld.state, x, true); });
    }

    void setLawState(const LoopModel & m, LoopData & d, int i, const double * x)
    {
      setState(m, d, i, x, true);
    }

    bool evaluateAgents(const LoopModel & m, LoopData & d, double t, const VectorXd & q,
                        const Eigen::Ref<const VectorXd> & v, const double * x, double * xdot, bool record,
                        bool start)
    {
      const PlantModel & p = m.plant;
      for (int i = 0; i < m.nAgents(); ++i)
      {
        const std::size_t ii = static_cast<std::size_t>(i);
        LoopAgent & a = *d.agents[ii];
        const Eigen::Index off = d.x_start[ii], n = d.x_size[ii];
        if (a.failed)
        {
          std::fill(xdot + off, xdot + off + n, 0.0);
          continue;
        }
        a.qm = q.segment(p.q_start[ii], p.arms[ii].nq());
        a.dqm = v.segment(p.v_start[ii], p.arms[ii].nv());
        if (!start)
          setState(m, d, i, x + off, false);
        if (!callAgent(m, d, i, t, start, record))
          return false;
        visitLaw(m, d, i,
                 [&](const auto & law, auto & ld) { copyState<TraitsOf<decltype(law)>>(ld.rate, xdot + off, true); });
      }
      return true;
    }
  } // namespace detail

  namespace detail
  {
    /// AgentBank.failures_due + EventLog.failure (+ the engine's release).
    void failuresDue(const LoopModel & m, LoopData & d, double t)
    {
      const std::vector<LoopFailure> & fs = m.settings.failures;
      while (d.next_failure < fs.size() && fs[d.next_failure].time <= t + 1e-12)
      {
        const LoopFailure & f = fs[d.next_failure++];
        const std::size_t i = static_cast<std::size_t>(f.agent);
        LoopAgent & a = *d.agents[i];
        a.failed = true;
        a.tau_cmd.setZero();
        a.tau.setZero();
        d.forcing.tau_held.segment(m.plant.v_start[i], a.tau.size()).setZero();
        if (f.mode == FailureMode::Release)
        {
          d.active[i] = false;
          setActiveGrasps(m.plant, d.plant_data, d.active);  // allocates: once per release
        }
        addEvent(d, t, "agent_failure", format("agent %d failed (%s) at t = %.4f s", f.agent, modeName(f.mode), t),
                 f.agent);
      }
    }

    /// Recorder.record: the state at t with the step's grasp wrenches; returns the residual.
    double record(const LoopModel & m, LoopData & d, double t)
    {
      const PlantModel & p = m.plant;
      LoopLogs & L = d.logs;
      const Eigen::Index r = static_cast<Eigen::Index>(L.rows);
      if (r >= L.time.size())
        throw std::logic_error("Loop: no log row reserved (call reserveLogs before run)");
      const int oq = p.object_q, N = p.nAgents();
      const VectorXd & q = d.q;
      L.time[r] = t;
      L.position.row(r) = q.segment<3>(oq).transpose();
      Eigen::Vector4d z(q[oq + 6], q[oq + 3], q[oq + 4], q[oq + 5]);
      if (r > 0 && z.dot(L.quat_wxyz.row(r - 1).transpose()) < 0)  // z and -z are one rotation
        z = -z;
      L.quat_wxyz.row(r) = z.transpose();
      {
        const Matrix3d R = objectRotation(p, q);  // pin.Quaternion(q[3:7]).matrix()
        const Vector6d nu = d.v.segment<6>(p.object_v);
        L.twist.row(r).head<3>() = (R * nu.head<3>()).transpose();
        L.twist.row(r).tail<3>() = (R * nu.tail<3>()).transpose();
      }
      const std::pair<double, double> pr = constraintResidual(p, d.plant_data, q);
      const double res = std::max(pr.first, pr.second);
      L.residual[r] = res;

      // Internal wrench (I - G_M^+(R) G(R)^T) f with G_M^+(R) = blkdiag(diag(R, R)) D0 diag(R, R)^T.
      const Matrix3d R = Eigen::Quaterniond(q[oq + 6], q[oq + 3], q[oq + 4], q[oq + 5]).normalized().toRotationMatrix();
      const WrenchStack & wE = d.plant_data.acc.wrench_E;
      Vector3d F = Vector3d::Zero(), n = Vector3d::Zero();
      for (int i = 0; i < N; ++i)
      {
        const Vector3d pi = R * p.p_EO_O[static_cast<std::size_t>(i)];
        const Vector3d Fi = wE.row(i).head<3>().transpose();
        F += Fi;
        n += wE.row(i).tail<3>().transpose() - pi.cross(Fi);  // J_Oi^T f_i = [F; n - p x F]
      }
      Vector6d w_body;
      w_body.head<3>().noalias() = R.transpose() * F;
      w_body.tail<3>().noalias() = R.transpose() * n;
      d.u0.noalias() = m.distribution0 * w_body;
      for (int i = 0; i < N; ++i)
      {
        L.internal_wrench.row(r).segment<3>(6 * i) =
          wE.row(i).head<3>() - (R * d.u0.segment<3>(6 * i)).transpose();
        L.internal_wrench.row(r).segment<3>(6 * i + 3) =
          wE.row(i).tail<3>() - (R * d.u0.segment<3>(6 * i + 3)).transpose();
      }

      for (int i = 0; i < N; ++i)
      {
        const std::size_t ii = static_cast<std::size_t>(i);
        const LoopAgent & a = *d.agents[ii];
        const int nq = p.arms[ii].nq(), nv = p.arms[ii].nv();
        L.q[ii].row(r) = q.segment(p.q_start[ii], nq).transpose();
        L.dq[ii].row(r) = d.v.segment(p.v_start[ii], nv).transpose();
        L.tau_cmd[ii].row(r) = a.tau_cmd.transpose();
        L.tau[ii].row(r) = a.tau.transpose();
        L.wrench[ii].row(r) = wE.row(i);
        if (a.has_internals)
        {
          L.internals[ii].row(r) = a.internals.transpose();
          L.internals_logged[ii] = true;
        }
      }
      L.rows += 1;
      return res;
    }

    void checkDrift(const LoopModel & m, LoopData & d, double t, double res)
    {
      const double tol = m.settings.drift_tolerance;
      if (res > tol && !d.drifting)
      {
        d.drifting = true;
        addEvent(d, t, "constraint_drift", format("constraint residual %.3g exceeds %g at t = %.4f s", res, tol, t), -1,
                 true, res);
      }
    }

    void solverFallback(LoopData & d, double t)
    {
      if (d.plant_data.blockwise_fallbacks > 0 && !d.fell_back)
      {
        d.fell_back = true;
        addEvent(d, t, "solver_fallback",
                 format("the block-wise chain solve fell back to Pinocchio's constraintDynamics at t = %.4f s (an "
                        "arm's block is not positive definite: a singular arm)",
                        t));
      }
    }

    /// Recorder.keep: the unlogged step at t into the ring (copies into preallocated rows).
    void keepTail(LoopData & d, double t)
    {
      LoopTail & T = d.tail;
      if (T.capacity() == 0)
        return;
      const Eigen::Index r = static_cast<Eigen::Index>(T.next);
      T.t[r] = t;
      T.q.row(r) = d.q.transpose();
      T.v.row(r) = d.v.transpose();
      const WrenchStack & w = d.plant_data.acc.wrench_E;
      for (Eigen::Index i = 0; i < w.rows(); ++i)
        T.wrench_E.row(r).segment<6>(6 * i) = w.row(i);
      for (std::size_t i = 0; i < d.agents.size(); ++i)
      {
        const LoopAgent & a = *d.agents[i];
        T.tau_cmd.row(r).segment(T.col_nv[i], a.tau_cmd.size()) = a.tau_cmd.transpose();
        T.tau.row(r).segment(T.col_nv[i], a.tau.size()) = a.tau.transpose();
        T.internals.row(r).segment(T.col_w[i], a.internals.size()) = a.internals.transpose();
        T.has_internals(r, static_cast<Eigen::Index>(i)) = a.has_internals;
      }
      T.next = (T.next + 1) % T.capacity();
      T.count = std::min(T.count + 1, T.capacity());
    }

    /// Row r of the ring into the loop's state (what record() reads).
    void loadTail(LoopData & d, Eigen::Index r)
    {
      const LoopTail & T = d.tail;
      d.q = T.q.row(r).transpose();
      d.v = T.v.row(r).transpose();
      WrenchStack & w = d.plant_data.acc.wrench_E;
      for (Eigen::Index i = 0; i < w.rows(); ++i)
        w.row(i) = T.wrench_E.row(r).segment<6>(6 * i);
      for (std::size_t i = 0; i < d.agents.size(); ++i)
      {
        LoopAgent & a = *d.agents[i];
        a.tau_cmd = T.tau_cmd.row(r).segment(T.col_nv[i], a.tau_cmd.size()).transpose();
        a.tau = T.tau.row(r).segment(T.col_nv[i], a.tau.size()).transpose();
        a.internals = T.internals.row(r).segment(T.col_w[i], a.internals.size()).transpose();
        a.has_internals = T.has_internals(r, static_cast<Eigen::Index>(i));
      }
    }

    /// Recorder._log_tail: the kept steps appended to the logs (oldest first; the Python glue
    /// puts every row in time order and redoes the quaternion's sign continuity).
    void logTail(const LoopModel & m, LoopData & d)
    {
      if (d.tail_logged)
        return;
      d.tail_logged = true;
      LoopTail & T = d.tail;
      if (T.count == 0)
        return;
      // The state as it is now goes to the ring's free row (or a copy when full), is restored after.
      const std::size_t cap = T.capacity();
      const VectorXd q = d.q, v = d.v;  // (a stop: allocating here is fine)
      const WrenchStack w = d.plant_data.acc.wrench_E;
      std::vector<VectorXd> tau_cmd, tau, internals;
      std::vector<bool> has;
      for (const auto & a : d.agents)
      {
        tau_cmd.push_back(a->tau_cmd);
        tau.push_back(a->tau);
        internals.push_back(a->internals);
        has.push_back(a->has_internals);
      }
      for (std::size_t j = 0; j < T.count; ++j)
      {
        const Eigen::Index r = static_cast<Eigen::Index>((T.next + cap - T.count + j) % cap);
        loadTail(d, r);
        record(m, d, T.t[r]);
      }
      d.q = q;
      d.v = v;
      d.plant_data.acc.wrench_E = w;
      for (std::size_t i = 0; i < d.agents.size(); ++i)
      {
        LoopAgent & a = *d.agents[i];
        a.tau_cmd = tau_cmd[i];
        a.tau = tau[i];
        a.internals = internals[i];
        a.has_internals = has[i];
      }
      T.count = 0;
    }
  } // namespace detail

  const char * loopStatusName(LoopStatus s)
  {
    switch (s)
    {
    case LoopStatus::Running:
      return "running";
    case LoopStatus::Completed:
      return "completed";
    case LoopStatus::Stopped:
      return "stopped";
    case LoopStatus::Diverged:
      return "diverged";
    }
    return "?";
  }

  LoopModel::LoopModel(
    PlantModel plant_, std::vector<AgentLaw> agents_, Forcing disturbances_, MatrixXd distribution0_,
    LoopSettings settings_)
  : plant(std::move(plant_))
  , agents(std::move(agents_))
  , disturbances(std::move(disturbances_))
  , distribution0(std::move(distribution0_))
  , settings(std::move(settings_))
  {
    const int N = plant.nAgents();
    const LoopSettings & s = settings;
    if (static_cast<int>(agents.size()) != N)
      throw std::invalid_argument(format("Loop: %d agent laws for %d agents", int(agents.size()), N));
    for (int i = 0; i < N; ++i)
    {
      const ArmModel & la = lawArm(agents[static_cast<std::size_t>(i)]);
      const ArmModel & pa = plant.arms[static_cast<std::size_t>(i)];
      if (la.nq() != pa.nq() || la.nv() != pa.nv())
        throw std::invalid_argument(format("Loop: agent %d's law is for an arm of another size", i));
    }
    if (!(s.dt > 0) || !std::isfinite(s.dt))
      throw std::invalid_argument("Loop: dt must be a positive number of seconds");
    if (s.control_every < 1 || s.log_every < 1 || s.n_steps < 0)
      throw std::invalid_argument("Loop: control_every and log_every must be >= 1, n_steps >= 0");
    if (static_cast<int>(s.torque_limits.size()) != N)
      throw std::invalid_argument("Loop: one torque limit vector per agent");
    for (int i = 0; i < N; ++i)
      if (s.torque_limits[static_cast<std::size_t>(i)].size() != plant.arms[static_cast<std::size_t>(i)].nv())
        throw std::invalid_argument(format("Loop: agent %d's torque limits need one entry per joint", i));
    if (distribution0.rows() != 6 * N || distribution0.cols() != 6)
      throw std::invalid_argument("Loop: the distribution matrix at R = I must be 6N x 6");
    for (std::size_t j = 0; j < s.failures.size(); ++j)
    {
      const LoopFailure & f = s.failures[j];
      if (f.agent < 0 || f.agent >= N)
        throw std::invalid_argument(format("Loop: failure of agent %d: index out of range", f.agent));
      if (j > 0 && s.failures[j - 1].time > f.time)  // (NaN times pass: the Python queue keeps them too)
        throw std::invalid_argument("Loop: failures must be given in time order");
    }
    if (s.sensors.delay_samples != 0 && s.sensors.delay_samples != 1)
      throw std::invalid_argument("Loop: sensor delay_samples must be 0 or 1");
    if (!(s.sensors.encoder_resolution >= 0))
      throw std::invalid_argument("Loop: encoder_resolution must be non-negative");
    if (s.continuous
        && (s.control_every != 1 || s.sensors.noise_q || s.sensors.noise_dq || s.sensors.encoder_resolution > 0
            || s.sensors.delay_samples != 0))
      throw std::invalid_argument("Loop: continuous-time control needs control_every = 1 and ideal sensors");
    if (s.continuous && s.external)
      throw std::invalid_argument("Loop: external agents need sampled control (not continuous-time)");
    if (s.continuous && !(s.rtol > 0 && s.rtol < 1 && s.atol > 0))
      throw std::invalid_argument("Loop: rtol must be in (0, 1) and atol positive");
    disturbances.tau_held = VectorXd::Zero(plant.model.nv);
    checkForcing(plant, disturbances);

    // k dt < log_dense_until exactly as logged(k) evaluates it (the division only starts the search).
    dense_end = 0;
    if (s.log_dense_until > 0)
    {
      const double guess = std::ceil(s.log_dense_until / s.dt - 1e-9);
      dense_end = std::min(s.n_steps, std::max(0L, guess < 9.2e18 ? static_cast<long>(guess) : s.n_steps));
      while (dense_end > 0 && !(static_cast<double>(dense_end - 1) * s.dt < s.log_dense_until))
        --dense_end;
      while (dense_end < s.n_steps && static_cast<double>(dense_end) * s.dt < s.log_dense_until)
        ++dense_end;
    }
    n_logged = loggedBetween(0, s.n_steps);
    noise_width = 0;
    for (const ArmModel & a : plant.arms)
    {
      noise_offset.push_back(noise_width);
      noise_width += a.nq() + a.nv();
    }
  }

  bool LoopModel::logged(long k) const
  {
    // SimulationConfig.logged: k % log_every == 0 or k * dt < log_dense_until.
    return k % settings.log_every == 0 || static_cast<double>(k) * settings.dt < settings.log_dense_until;
  }

  long LoopModel::loggedBetween(long first, long end) const
  {
    // Every step before dense_end, then the multiples of log_every (SimulationConfig.logged_rows).
    first = std::max(0L, first);
    end = std::min(settings.n_steps, end);
    if (end <= first)
      return 0;
    const long e = settings.log_every;
    const auto multiples = [e](long a, long b) { return (b + e - 1) / e - (a + e - 1) / e; };  // in [a, b)
    const long dense = std::max(0L, std::min(end, dense_end) - first);
    const long from = std::max(first, dense_end);
    return dense + (end > from ? multiples(from, end) : 0);
  }

  namespace
  {
    /// One agent's side of the loop, its law's data and output layout (the width of its logged internals).
    std::unique_ptr<LoopAgent> newAgent(const AgentLaw & law, const ArmModel & arm,
                                        std::vector<std::pair<std::string, int>> & layout)
    {
      std::unique_ptr<LoopAgent> a(new LoopAgent);
      std::visit(
        [&](const auto & l) {
          typedef TraitsOf<decltype(l)> Traits;
          typename Traits::Data & ld = a->law_data.template emplace<typename Traits::Data>(l);
          Traits::visitOutputs(ld.out, [&](const char * name, const double *, Eigen::Index n) {
            layout.emplace_back(name, static_cast<int>(n));
          });
        },
        law);
      int width = 0;
      for (const auto & e : layout)
        width += e.second;
      a->qm = VectorXd::Zero(arm.nq());
      a->dqm = VectorXd::Zero(arm.nv());
      a->prev_q = VectorXd::Zero(arm.nq());
      a->prev_dq = VectorXd::Zero(arm.nv());
      a->tau_cmd = VectorXd::Zero(arm.nv());
      a->tau_cmd_peak = VectorXd::Zero(arm.nv());
      a->tau = VectorXd::Zero(arm.nv());
      a->internals = VectorXd::Zero(width);
      return a;
    }

    /// The ring of the last kTailPeriods control periods' unlogged steps (Recorder.keep).
    void newTail(const LoopModel & m, LoopData & d, std::size_t capacity)
    {
      // Uninitialized blocks (every row is written before it is read): the pages are only
      // touched as the ring fills, so even a long tail costs nothing up front.
      const PlantModel & p = m.plant;
      const Eigen::Index n = static_cast<Eigen::Index>(capacity), N = p.nAgents();
      LoopTail & T = d.tail;
      Eigen::Index nv = 0, w = 0;
      for (std::size_t i = 0; i < d.agents.size(); ++i)
      {
        T.col_nv.push_back(nv);
        T.col_w.push_back(w);
        nv += p.arms[i].nv();
        w += d.agents[i]->internals.size();
      }
      T.t.resize(n);
      T.q.resize(n, p.model.nq);
      T.v.resize(n, p.model.nv);
      T.wrench_E.resize(n, 6 * N);
      T.tau_cmd.resize(n, nv);
      T.tau.resize(n, nv);
      T.internals.resize(n, w);
      T.has_internals.resize(n, N);
    }

    /// The laws' continuous states (their layout in d.x) and the Dormand-Prince scratch.
    void newContinuous(const LoopModel & m, LoopData & d)
    {
      const PlantModel & p = m.plant;
      Eigen::Index nx = 0;
      for (int i = 0; i < p.nAgents(); ++i)
      {
        const Eigen::Index n = detail::lawStateSize(m, d, i);
        d.x_start.push_back(nx);
        d.x_size.push_back(n);
        nx += n;
      }
      d.x = VectorXd::Zero(nx);
      if (!m.settings.continuous)
        return;
      const Eigen::Index ny = 2 * p.model.nv + nx;
      d.K = RowMatrixXd::Zero(7, ny);
      d.y0 = d.y1 = d.ys = d.err = VectorXd::Zero(ny);
      d.cq = d.q_start = VectorXd::Zero(p.model.nq);
      d.ys_dq = d.cv = VectorXd::Zero(p.model.nv);
      d.h = m.settings.dt;
    }

    /// The logs resized to `rows` (kept rows copied; new rows zero, NaN for the internals).
    void resizeLogs(LoopLogs & L, Eigen::Index rows)
    {
      const Eigen::Index old = L.time.size();
      const double nan = std::numeric_limits<double>::quiet_NaN();
      auto grow = [&](auto & X, double fill) {
        X.conservativeResize(rows, X.cols());
        if (rows > old)
          X.bottomRows(rows - old).setConstant(fill);
      };
      L.time.conservativeResize(rows);
      L.residual.conservativeResize(rows);
      if (rows > old)
      {
        L.time.tail(rows - old).setZero();
        L.residual.tail(rows - old).setZero();
      }
      for (RowMatrixXd * X : {&L.position, &L.quat_wxyz, &L.twist, &L.internal_wrench})
        grow(*X, 0.0);
      for (std::vector<RowMatrixXd> * Xs : {&L.q, &L.dq, &L.tau_cmd, &L.tau, &L.wrench})
        for (RowMatrixXd & X : *Xs)
          grow(X, 0.0);
      for (RowMatrixXd & X : L.internals)
        grow(X, nan);
    }
  } // namespace

  LoopData::LoopData(const LoopModel & m, const VectorXd & q0, const VectorXd & v0)
  : q(q0)
  , v(v0)
  , plant_data(m.plant)
  , forcing(m.disturbances)
  {
    const PlantModel & p = m.plant;
    const int N = p.nAgents();
    if (q0.size() != p.model.nq || v0.size() != p.model.nv)
      throw std::invalid_argument(
        format("Loop: q0 needs %d entries and v0 %d (the plant's nq, nv)", p.model.nq, p.model.nv));
    forcing.tau_held = VectorXd::Zero(p.model.nv);
    active.assign(static_cast<std::size_t>(N), true);
    commanded.assign(static_cast<std::size_t>(N), false);
    for (int i = 0; i < N; ++i)
    {
      const std::size_t ii = static_cast<std::size_t>(i);
      output_layouts.emplace_back();
      agents.push_back(newAgent(m.agents[ii], p.arms[ii], output_layouts.back()));
      const Eigen::Index w = agents.back()->internals.size();
      logs.q.push_back(RowMatrixXd(0, p.arms[ii].nq()));
      logs.dq.push_back(RowMatrixXd(0, p.arms[ii].nv()));
      logs.tau_cmd.push_back(RowMatrixXd(0, p.arms[ii].nv()));
      logs.tau.push_back(RowMatrixXd(0, p.arms[ii].nv()));
      logs.wrench.push_back(RowMatrixXd(0, 6));
      logs.internals.push_back(RowMatrixXd(0, w));
    }
    logs.position = RowMatrixXd(0, 3);
    logs.quat_wxyz = RowMatrixXd(0, 4);
    logs.twist = RowMatrixXd(0, 6);
    logs.internal_wrench = RowMatrixXd(0, 6 * N);
    logs.internals_logged.assign(static_cast<std::size_t>(N), false);
    u0 = VectorXd::Zero(6 * N);
    events.reserve(16);
    newTail(m, *this,
            m.settings.continuous ? 0
                                  : static_cast<std::size_t>(std::min(
                                      m.settings.n_steps, static_cast<long>(kTailPeriods) * m.settings.control_every)));
    newContinuous(m, *this);
    noise = RowMatrixXd::Zero(0, m.noise_width);
    reserveLogs(m, *this, 0);
  }

  long reserveLogs(const LoopModel & m, LoopData & d, long n_steps)
  {
    // Rows the next n_steps steps may log, and the tail a stop appends.
    const long need = d.logs.rows + static_cast<long>(d.tail.capacity())
                      + m.loggedBetween(d.k, d.k + std::max(0L, std::min(n_steps, m.settings.n_steps)));
    const long total = m.n_logged + static_cast<long>(d.tail.capacity());
    const long have = static_cast<long>(d.logs.time.size());
    if (need <= have)
      return have;
    // Grow geometrically (few copies), by at most ~256 MB at a time (each call stays short, so a
    // caller running in chunks sees Ctrl-C between them), never past what the run can log.
    const long row_bytes = 8 * (m.noise_width + 6 * m.nAgents() + 21 + static_cast<long>(d.agents.size()) * 12
                                + static_cast<long>(d.agents.empty() ? 0 : d.agents[0]->internals.size()));
    const long step = std::max(1L << 10, std::min(have, (256L << 20) / std::max(1L, row_bytes)));
    resizeLogs(d.logs, std::min(total, std::max(need, have + step)));
    return static_cast<long>(d.logs.time.size());
  }

  void setNoise(const LoopModel & m, LoopData & d, long first, const RowMatrixXd & rows)
  {
    if (rows.cols() != m.noise_width)
      throw std::invalid_argument(
        format("set_noise: rows need %d columns (q then dq noise of every agent)", m.noise_width));
    if (first < 0)
      throw std::invalid_argument("set_noise: first control instant must be >= 0");
    d.noise = rows;
    d.noise_first = first;
  }

  bool run(const LoopModel & m, LoopData & d, long n_steps)
  {
    using namespace detail;
    const LoopSettings & s = m.settings;
    if (s.continuous)
      return runContinuous(m, d, n_steps);
    for (long j = 0; j < n_steps && !d.ended(); ++j)
    {
      if (d.k >= s.n_steps)
      {
        d.status = LoopStatus::Completed;
        break;
      }
      const long k = d.k;
      const double t = static_cast<double>(k) * s.dt;  // Python: t = k * dt
      failuresDue(m, d, t);  // (again after a pause: no new failure is due at the same t)
      if (k % s.control_every == 0 && !(s.external ? externalControl(m, d, k) : controlAgents(m, d, t, k)))
        break;
      try
      {
        coopmanip::step(m.plant, d.plant_data, t, d.q, d.v, s.dt, d.forcing, s.scheme, s.project);
      }
      catch (const NonFiniteStateError & e)
      {
        nonFinite(d, t + s.dt, e.what());
        break;
      }
      catch (const LinAlgError & e)
      {
        nonFinite(d, t + s.dt, e.what());
        break;
      }
      solverFallback(d, t);
      if (m.logged(k))
      {
        checkDrift(m, d, t, record(m, d, t));
      }
      else
        keepTail(d, t);
      d.q = d.plant_data.q_next;
      d.v = d.plant_data.v_next;
      if (!(d.q.allFinite() && d.v.allFinite()))
      {
        nonFinite(d, t + s.dt, "");
        break;
      }
      d.k = k + 1;
    }
    if (!d.ended() && d.k >= s.n_steps)
      d.status = LoopStatus::Completed;
    if (d.status == LoopStatus::Stopped || d.status == LoopStatus::Diverged)
      logTail(m, d);
    return d.ended();
  }
  // --- external agents -----------------------------------------------------------------------

  namespace
  {
    /// The pending agent i (std::logic_error when the loop awaits no command from it).
    LoopAgent & pendingAgent(const LoopModel & m, LoopData & d, int i)
    {
      if (!m.settings.external)
        throw std::logic_error("Loop: not a loop of external agents (external = false)");
      if (!d.awaiting || d.ended())
        throw std::logic_error("Loop: no control instant is awaiting commands");
      if (i < 0 || i >= m.nAgents())
        throw std::invalid_argument(format("Loop: agent %d: index out of range", i));
      LoopAgent & a = *d.agents[static_cast<std::size_t>(i)];
      if (a.failed)
        throw std::logic_error(format("Loop: agent %d has failed: it gives no command", i));
      if (d.commanded[static_cast<std::size_t>(i)])
        throw std::logic_error(format("Loop: agent %d's command for step %ld was given already", i, d.k));
      return a;
    }

    /// The run stops at the pending instant with event e (the loop's stop: tail logged).
    void stopWith(const LoopModel & m, LoopData & d, LoopEvent e)
    {
      d.events.push_back(std::move(e));
      d.status = LoopStatus::Stopped;
      d.awaiting = false;
      detail::logTail(m, d);
    }
  } // namespace

  void setCommand(const LoopModel & m, LoopData & d, int i, const VectorXd & tau_cmd, const VectorXd & outputs)
  {
    LoopAgent & a = pendingAgent(m, d, i);
    if (tau_cmd.size() != a.tau_cmd.size() || outputs.size() != a.internals.size())
      throw std::invalid_argument(format("set_command: agent %d's command needs %ld torques and %ld outputs, got %ld "
                                         "and %ld",
                                         i, long(a.tau_cmd.size()), long(a.internals.size()), long(tau_cmd.size()),
                                         long(outputs.size())));
    const double t = static_cast<double>(d.k) * m.settings.dt;
    if (!tau_cmd.allFinite())
    {
      stopWith(m, d, nonFiniteCommandEvent(i, t));
      return;
    }
    a.tau_cmd = tau_cmd;
    // The reported outputs into the law's own output struct (the same layout), for its funnel ratios.
    visitLaw(m, d, i, [&](const auto & law, auto & ld) {
      typedef TraitsOf<decltype(law)> Traits;
      const double * src = outputs.data();
      Traits::visitOutputs(ld.out, [&](const char *, const double * x, Eigen::Index n) {
        std::copy(src, src + n, const_cast<double *>(x));  // ld.out is this loop's own (non-const) data
        src += n;
      });
      double rs, rv;
      Traits::funnelRatios(ld.out, rs, rv);
      keepMax(a.funnel_ratio_max, rs);
      keepMax(a.velocity_funnel_ratio_max, rv);
    });
    a.internals = outputs;
    holdCommand(m, d, i, true);
    d.commanded[static_cast<std::size_t>(i)] = true;
  }

  void stopByAgent(const LoopModel & m, LoopData & d, int i, const std::string & kind, const std::string & message,
                   double time, double value, const std::string & quantity)
  {
    pendingAgent(m, d, i);
    const double t = static_cast<double>(d.k) * m.settings.dt;
    if (kind == "non_finite_command")
    {
      stopWith(m, d, nonFiniteCommandEvent(i, t));
      return;
    }
    control::ControllerStop stop;
    stop.kind = kind == "singular_configuration" ? control::StopKind::SingularConfiguration
                                                 : control::StopKind::FunnelLeft;
    stop.message = message;
    stop.time = time;
    stop.value = value;
    stop.quantity = quantity;
    stopWith(m, d, lawStopEvent(stop, i, t));
  }

  void abortRun(const LoopModel & m, LoopData & d, const std::string & kind, const std::string & message, int agent)
  {
    if (!m.settings.external || !d.awaiting || d.ended())
      throw std::logic_error("Loop: no control instant is awaiting commands");
    stopWith(m, d, makeEvent(static_cast<double>(d.k) * m.settings.dt, kind.c_str(), message, agent));
  }
} // namespace coopmanip
