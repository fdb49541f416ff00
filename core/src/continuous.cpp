// Mirror of coopmanip/sim/continuous.py: continuous-time control, the laws evaluated at every
// stage of Dormand-Prince 5(4) (see that module's docstring for the ODE, the step-size rule
// and the handling of a stop at a stage). Same names and order as the Python reference:
// _Rhs -> rhs, _dopri_step -> dopriStep, _Integrator.advance -> advance, simulate_continuous
// -> runContinuous. No Pinocchio algorithm here (integrateConfiguration, forwardDynamics and
// projectToConstraints live in integrate.cpp / plant.cpp).
#include <algorithm>
#include <cmath>
#include <limits>

#include "coopmanip/loop.hpp"
#include "loop_detail.hpp"

namespace coopmanip
{
  namespace
  {
    using control::format;

    /// STOP_RESOLUTION: the step size (s) below which a stop at a stage is the run's.
    constexpr double kStopResolution = 1e-7;
    /// Accepted Dormand-Prince steps one run() call takes at most (0.25 s on four UR5 with the
    /// PPC: 254 us a step; the caller sees Ctrl-C between calls).
    constexpr long kStepsPerRun = 1000;

    // Dormand-Prince 5(4): SciPy's RK45 tableau (C, A, B, E; E over the seven stages).
    constexpr double C[7] = {0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0};
    constexpr double A[6][5] = {
      {0.0, 0.0, 0.0, 0.0, 0.0},
      {1.0 / 5.0, 0.0, 0.0, 0.0, 0.0},
      {3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0},
      {44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0},
      {19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0, 0.0},
      {9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0}};
    constexpr double B[6] = {35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0};
    constexpr double E[7] = {-71.0 / 57600.0, 0.0,          71.0 / 16695.0, -71.0 / 1920.0,
                             17253.0 / 339200.0, -22.0 / 525.0, 1.0 / 40.0};

    typedef Eigen::Map<VectorXd> Row;

    Row kRow(LoopData & d, int s)
    {
      return Row(d.K.row(s).data(), d.K.cols());
    }

    /// _Rhs.__call__: y' = f(t, y) from the chart at d.q_start into `out`; false on a law's stop
    /// (d.stage_stop). The plant's acceleration is left in d.plant_data.acc.
    bool rhs(const LoopModel & m, LoopData & d, double t, const VectorXd & y, Row out, bool record, bool wrenches)
    {
      const int nv = m.plant.model.nv;
      d.ys_dq = y.head(nv);
      integrateConfiguration(m.plant, d.q_start, d.ys_dq, d.cq);
      d.cv = y.segment(nv, nv);
      if (!detail::evaluateAgents(m, d, t, d.cq, d.cv, y.data() + 2 * nv, out.data() + 2 * nv, record, false))
        return false;
      Vector6d w;
      PlantData & pd = d.plant_data;
      const bool has_w = evalForcing(m.plant, pd, d.forcing, t, d.cq, d.cv, pd.tau_stage, w);
      forwardDynamics(m.plant, pd, d.cq, d.cv, pd.tau_stage, has_w ? &w : nullptr, wrenches);
      out.head(nv) = d.cv;
      out.segment(nv, nv) = pd.acc.a;
      ++d.evaluations;
      return true;
    }

    /// _error_norm: RMS of err / (atol + rtol max(|y0|, |y1|)).
    double errorNorm(const LoopSettings & s, const VectorXd & err, const VectorXd & y0, const VectorXd & y1)
    {
      if (err.size() == 0)
        return 0.0;
      const auto scale = s.atol + s.rtol * y0.cwiseAbs().cwiseMax(y1.cwiseAbs()).array();
      return std::sqrt((err.array() / scale).square().mean());
    }

    enum class Attempt
    {
      Done,  ///< error norm in `err_norm`
      Stop   ///< a law stopped at a stage (d.stage_stop)
    };

    /// _dopri_step: one attempt of size h from (t, y0) with K.row(0) = f(t, y0); y1 = d.y1.
    Attempt dopriStep(const LoopModel & m, LoopData & d, double t, double h, double & err_norm)
    {
      for (int s = 1; s < 6; ++s)
      {
        d.ys = d.y0;
        for (int j = 0; j < s; ++j)
          d.ys.noalias() += (h * A[s][j]) * kRow(d, j);
        if (!rhs(m, d, t + C[s] * h, d.ys, kRow(d, s), false, false))
          return Attempt::Stop;
      }
      d.y1 = d.y0;
      for (int j = 0; j < 6; ++j)
        d.y1.noalias() += (h * B[j]) * kRow(d, j);
      if (!rhs(m, d, t + h, d.y1, kRow(d, 6), false, false))
        return Attempt::Stop;
      if (!(d.K.allFinite() && d.y1.allFinite()))
      {
        err_norm = std::numeric_limits<double>::infinity();
        return Attempt::Done;
      }
      d.err.setZero();
      for (int j = 0; j < 7; ++j)
        d.err.noalias() += (h * E[j]) * kRow(d, j);
      err_norm = errorNorm(m.settings, d.err, d.y0, d.y1);
      return Attempt::Done;
    }

    /// _Integrator.advance (dopri5): from the accepted point d.t (K.row(0) = f there) one
    /// accepted step towards t1; d.t, d.q, d.v, d.x at its end, projected. False on the run's
    /// stop (d.stage_stop). Throws NonFiniteStateError on a step-size underflow.
    bool advance(const LoopModel & m, LoopData & d, double t1)
    {
      const LoopSettings & s = m.settings;
      const int nv = m.plant.model.nv;
      const double t = d.t, span = t1 - t;
      double h = 0.0, err = 0.0;
      for (;;)
      {
        h = std::min(d.h, span);
        if (span - h <= 1e-9 * span)  // no sliver left before t1 (rounding of t + h)
          h = span;
        if (h < 1e-14 * std::max(1.0, std::abs(t)))
          throw NonFiniteStateError(format("step size underflow (%.3g s) at t = %.6f s", h, t));
        if (dopriStep(m, d, t, h, err) == Attempt::Stop)
        {
          if (h <= kStopResolution)
            return false;
          d.h = h / 4.0;  // the stage lay off the solution: retry closer
          ++d.steps_rejected;
          continue;
        }
        const double factor = err > 0.0 ? 0.9 * std::pow(err, -0.2) : 10.0;
        if (err <= 1.0)
        {
          const bool clamped = h < d.h;
          const double h_next = h * std::min(10.0, std::max(0.2, factor));
          d.h = std::min(clamped ? std::max(h_next, d.h) : h_next, s.dt);
          break;
        }
        d.h = h * std::max(0.2, factor);
        ++d.steps_rejected;
      }
      d.t = (h == span) ? t1 : t + h;
      d.ys_dq = d.y1.head(nv);
      integrateConfiguration(m.plant, d.q_start, d.ys_dq, d.q);
      d.v = d.y1.segment(nv, nv);
      projectToConstraints(m.plant, d.plant_data, d.q, d.v);
      // set_law_states, then the loop's copy from the laws (their boxes applied)
      d.x = d.y1.tail(d.x.size());
      for (int i = 0; i < m.nAgents(); ++i)
      {
        const std::size_t ii = static_cast<std::size_t>(i);
        detail::setLawState(m, d, i, d.x.data() + d.x_start[ii]);
        detail::getLawState(m, d, i, d.x.data() + d.x_start[ii]);
      }
      ++d.steps_accepted;
      d.h_min = std::min(d.h_min, h);
      d.h_max = std::max(d.h_max, h);
      return true;
    }

    /// y0 = [0, v, x] at the accepted point (chart at q).
    void startChart(const LoopModel & m, LoopData & d)
    {
      const int nv = m.plant.model.nv;
      d.q_start = d.q;
      d.y0.head(nv).setZero();
      d.y0.segment(nv, nv) = d.v;
      d.y0.tail(d.x.size()) = d.x;
    }

    void commitStop(LoopData & d)
    {
      d.events.push_back(d.stage_stop);
      d.status = LoopStatus::Stopped;
    }
  } // namespace

  bool runContinuous(const LoopModel & m, LoopData & d, long n_intervals)
  {
    using namespace detail;
    const LoopSettings & s = m.settings;
    const long n = s.n_steps;
    const double dt = s.dt;
    long done = 0;
    try
    {
      if (!d.continuous_started)
      {
        d.continuous_started = true;
        failuresDue(m, d, 0.0);
        // AgentBank.start_continuous: initialize from the exact state, one call, the states
        d.err.setZero();
        if (!evaluateAgents(m, d, 0.0, d.q, d.v, d.x.data(), d.err.data(), false, true))
        {
          commitStop(d);
          return true;
        }
        for (int i = 0; i < m.nAgents(); ++i)
          getLawState(m, d, i, d.x.data() + d.x_start[static_cast<std::size_t>(i)]);
      }
      // At most kStepsPerRun accepted steps per call: a stiff stretch (millions of steps in one
      // grid interval) still returns to the caller, who sees Ctrl-C there. Each pass starts from
      // the state it is given, so stopping between passes changes nothing.
      const long accepted0 = d.steps_accepted;
      while (!d.ended() && d.k < n && done < n_intervals && d.steps_accepted - accepted0 < kStepsPerRun)
      {
        const bool on_grid = d.t == static_cast<double>(d.k) * dt;
        startChart(m, d);
        if (!rhs(m, d, d.t, d.y0, kRow(d, 0), true, on_grid && m.logged(d.k)))
        {
          commitStop(d);
          break;
        }
        if (on_grid)
        {
          if (m.logged(d.k))
            checkDrift(m, d, d.t, record(m, d, d.t));
          d.k += 1;
          ++done;
        }
        const double t_fail = d.next_failure < s.failures.size() ? s.failures[d.next_failure].time
                                                                  : std::numeric_limits<double>::infinity();
        const double t_grid = static_cast<double>(d.k) * dt;
        const double t1 = t_fail > d.t + 1e-12 ? std::min(t_grid, t_fail) : t_grid;
        if (!advance(m, d, t1))
        {
          commitStop(d);
          break;
        }
        solverFallback(d, d.t);
        if (d.t == t1 && t1 != t_fail)
          d.t = t_grid;  // exactly on the grid
        if (!(d.q.allFinite() && d.v.allFinite()))
        {
          nonFinite(d, d.t, "");
          break;
        }
        failuresDue(m, d, d.t);
      }
    }
    catch (const NonFiniteStateError & e)
    {
      nonFinite(d, d.t, e.what());
    }
    catch (const LinAlgError & e)
    {
      nonFinite(d, d.t, e.what());
    }
    if (!d.ended() && d.k >= n)
      d.status = LoopStatus::Completed;
    return d.ended();
  }
} // namespace coopmanip
