// Private: the pieces of the loop (loop.cpp) that the continuous-time loop (continuous.cpp)
// shares; mirror of the Python AgentBank / Recorder / EventLog methods both loops call.
#pragma once

#include <string>

#include "coopmanip/loop.hpp"

namespace coopmanip
{
  namespace detail
  {
    void addEvent(LoopData & d, double time, const char * kind, std::string message, int agent = -1,
                  bool has_value = false, double value = 0.0, std::string quantity = std::string());

    /// EventLog.non_finite; the run is diverged.
    void nonFinite(LoopData & d, double t, const char * detail);

    /// AgentBank.failures_due + EventLog.failure (+ the engine's release) at t.
    void failuresDue(const LoopModel & m, LoopData & d, double t);

    /// Recorder.record: the state d.q, d.v at t with d.plant_data.acc's grasp wrenches; the residual.
    double record(const LoopModel & m, LoopData & d, double t);

    /// EventLog.residual: the first residual above the drift tolerance is an event.
    void checkDrift(const LoopModel & m, LoopData & d, double t, double res);

    /// EventLog.solver_fallback: the first block-wise solve that fell back is an event.
    void solverFallback(LoopData & d, double t);

    /// Size of agent i's continuous law state (AdaptiveController.law_state; 0 for static laws).
    Eigen::Index lawStateSize(const LoopModel & m, LoopData & d, int i);
    /// Agent i's law state into x[0 .. size).
    void getLawState(const LoopModel & m, LoopData & d, int i, double * x);
    /// Agent i takes the accepted state x (inside its projection boxes).
    void setLawState(const LoopModel & m, LoopData & d, int i, const double * x);

    /// AgentBank.evaluate (start: AgentBank.start_continuous): every working agent's law at the
    /// exact (t, q, v) with the laws' states x (the layout of d.x), the states' rates into xdot,
    /// the saturated torques into d.forcing.tau_held. `record`: an accepted point (statistics
    /// and logged internals). False on a stop, its event in d.stage_stop (not recorded).
    bool evaluateAgents(const LoopModel & m, LoopData & d, double t, const VectorXd & q,
                        const Eigen::Ref<const VectorXd> & v, const double * x, double * xdot, bool record,
                        bool start);
  } // namespace detail
} // namespace coopmanip
