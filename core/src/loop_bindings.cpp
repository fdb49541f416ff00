// Thin nanobind bindings of the sampled-data loop (module coopmanip_core._loop).
//
// PlantModel, Forcing (module _core) and the laws (module _laws) are the types those
// modules bind; both are imported first (nanobind shares types between the extension
// modules of one interpreter). The Python glue is coopmanip_core/loop.py (class Loop) and,
// from coopmanip's own objects, coopmanip/sim/compiled/loop.py.
//
//   model = LoopModel(plant, laws, disturbances, distribution0, dt=..., ...)
//   data = LoopData(model, q0, v0)
//   ended = run(model, data, n)        # at most n steps, the GIL released meanwhile
//   set_noise(model, data, first, rows); logs(data); data.events; data.status
#include <optional>
#include <tuple>

#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include "coopmanip/loop.hpp"

namespace nb = nanobind;
using namespace nb::literals;
using namespace coopmanip;

namespace
{
  FailureMode modeFromString(const std::string & s)
  {
    if (s == "limp")
      return FailureMode::Limp;
    if (s == "release")
      return FailureMode::Release;
    throw std::invalid_argument("failure mode '" + s + "': use limp or release");
  }

  /// The law `o` is, when it is one of L..., else a TypeError naming the laws.
  template<typename... L>
  AgentLaw lawFromPython(const nb::handle & o, std::size_t i, control::LawList<L...>)
  {
    std::optional<AgentLaw> out;
    const bool found = ((nb::isinstance<L>(o) ? (out.emplace(nb::cast<const L &>(o)), true) : false) || ...);
    if (!found)
    {
      std::string names;
      ((names += (names.empty() ? "" : ", ") + std::string(control::LawTraits<L>::name)), ...);
      throw nb::type_error(("Loop: agent " + std::to_string(i) + ": a law of coopmanip_core._laws is needed ("
                            + names + "), got " + std::string(nb::type_name(o.type()).c_str()))
                             .c_str());
    }
    return std::move(*out);
  }

  nb::object eventValue(const LoopEvent & e)
  {
    return e.has_value ? nb::cast(e.value) : nb::none();
  }

  /// The rows logged so far, as new numpy arrays (see the docstring of `logs` below).
  nb::dict logsDict(const LoopData & d)
  {
    const LoopLogs & L = d.logs;
    const Eigen::Index n = static_cast<Eigen::Index>(L.rows);
    nb::dict out;
    out["time"] = VectorXd(L.time.head(n));
    out["position"] = RowMatrixXd(L.position.topRows(n));
    out["quat_wxyz"] = RowMatrixXd(L.quat_wxyz.topRows(n));
    out["twist"] = RowMatrixXd(L.twist.topRows(n));
    out["internal_wrench"] = RowMatrixXd(L.internal_wrench.topRows(n));
    out["constraint_residual"] = VectorXd(L.residual.head(n));
    nb::list agents;
    for (std::size_t i = 0; i < L.q.size(); ++i)
    {
      nb::dict a;
      a["q"] = RowMatrixXd(L.q[i].topRows(n));
      a["dq"] = RowMatrixXd(L.dq[i].topRows(n));
      a["tau_cmd"] = RowMatrixXd(L.tau_cmd[i].topRows(n));
      a["tau"] = RowMatrixXd(L.tau[i].topRows(n));
      a["wrench"] = RowMatrixXd(L.wrench[i].topRows(n));
      a["internals"] = RowMatrixXd(L.internals[i].topRows(n));
      a["has_controller"] = bool(L.internals_logged[i]);
      const LoopAgent & ag = *d.agents[i];
      nb::dict st;
      st["calls"] = ag.calls;
      st["tau_cmd_peak"] = VectorXd(ag.tau_cmd_peak);
      st["saturated"] = ag.saturated;
      st["funnel_ratio_max"] = ag.funnel_ratio_max;
      st["velocity_funnel_ratio_max"] = ag.velocity_funnel_ratio_max;
      a["control_stats"] = st;
      agents.append(a);
    }
    out["agents"] = agents;
    return out;
  }

  /// LoopEvent (and the modules whose types the loop takes).
  void bindEvent(nb::module_ & m)
  {
    m.doc() = "coopmanip C++ core: the whole sampled-data loop (mirror of coopmanip.sim.runner.simulate)";
    nb::module_::import_("coopmanip_core._core");  // PlantModel, Forcing
    nb::module_::import_("coopmanip_core._laws");  // the laws

    nb::class_<LoopEvent>(m, "LoopEvent", "One event of the run (coopmanip.io.results.Event's fields).")
      .def_ro("time", &LoopEvent::time)
      .def_ro("kind", &LoopEvent::kind)
      .def_ro("message", &LoopEvent::message)
      .def_ro("agent", &LoopEvent::agent)
      .def_prop_ro("value", &eventValue, "The offending number, or None.")
      .def_ro("quantity", &LoopEvent::quantity)
      .def("__repr__", [](const LoopEvent & e) { return "LoopEvent(" + e.kind + ": " + e.message + ")"; });
  }

  /// LoopModel.
  void bindModel(nb::module_ & m)
  {
    nb::class_<LoopModel>(m, "LoopModel", "Immutable description of one run: plant, agents' laws, settings.")
      .def(
        "__init__",
        [](LoopModel * self, const PlantModel & plant, const std::vector<nb::object> & laws,
           const Forcing & disturbances, const MatrixXd & distribution0, double dt, int control_every, long n_steps,
           const std::string & scheme, bool project, bool saturate, const std::vector<VectorXd> & torque_limits,
           int log_every, double log_dense_until, double drift_tolerance,
           const std::vector<std::tuple<double, int, std::string>> & failures, bool noise_q, bool noise_dq,
           double encoder_resolution, int delay_samples, bool continuous, double rtol, double atol, bool external) {
          std::vector<AgentLaw> agents;
          agents.reserve(laws.size());
          for (std::size_t i = 0; i < laws.size(); ++i)
            agents.push_back(lawFromPython(laws[i], i, control::Laws()));
          LoopSettings s;
          s.dt = dt;
          s.control_every = control_every;
          s.n_steps = n_steps;
          s.scheme = schemeFromString(scheme);
          s.project = project;
          s.saturate = saturate;
          s.torque_limits = torque_limits;
          s.log_every = log_every;
          s.log_dense_until = log_dense_until;
          s.drift_tolerance = drift_tolerance;
          for (const auto & f : failures)
            s.failures.push_back(LoopFailure{std::get<0>(f), std::get<1>(f), modeFromString(std::get<2>(f))});
          s.sensors.noise_q = noise_q;
          s.sensors.noise_dq = noise_dq;
          s.sensors.encoder_resolution = encoder_resolution;
          s.sensors.delay_samples = delay_samples;
          s.continuous = continuous;
          s.rtol = rtol;
          s.atol = atol;
          s.external = external;
          new (self) LoopModel(plant, std::move(agents), disturbances, distribution0, std::move(s));
        },
        "plant"_a, "laws"_a, "disturbances"_a, "distribution0"_a, "dt"_a, "control_every"_a, "n_steps"_a,
        "scheme"_a = "rk4", "project"_a = true, "saturate"_a = true, "torque_limits"_a, "log_every"_a = 1,
        "log_dense_until"_a = 0.0, "drift_tolerance"_a = 1e-6,
        "failures"_a = std::vector<std::tuple<double, int, std::string>>(), "noise_q"_a = false,
        "noise_dq"_a = false, "encoder_resolution"_a = 0.0, "delay_samples"_a = 0, "continuous"_a = false,
        "rtol"_a = 1e-6, "atol"_a = 1e-8, "external"_a = false,
        "laws: one coopmanip_core._laws law per agent (copied); disturbances: a Forcing with the paper's "
        "disturbances (its tau_held is ignored); distribution0: G_M^+ at R = I (6N x 6); failures: "
        "(time, agent, 'limp' | 'release') in time order; noise_q / noise_dq: the run's sensors add the noise "
        "given by set_noise; continuous: the laws at every stage of Dormand-Prince 5(4) under rtol, atol "
        "(dt the logging grid, n_steps its intervals); external: the agents' commands come from outside "
        "(readings, set_command, stop_by_agent, abort_run; the laws only give the layout of their outputs).")
      .def_prop_ro("n_agents", &LoopModel::nAgents)
      .def_ro("n_logged", &LoopModel::n_logged, "Rows of the logs (SimulationConfig.logged over the run).")
      .def_ro("noise_width", &LoopModel::noise_width)
      .def_ro("noise_offset", &LoopModel::noise_offset)
      .def_prop_ro("n_steps", [](const LoopModel & mm) { return mm.settings.n_steps; })
      .def_prop_ro("control_every", [](const LoopModel & mm) { return mm.settings.control_every; })
      .def_prop_ro("dt", [](const LoopModel & mm) { return mm.settings.dt; })
      .def("logged", &LoopModel::logged, "k"_a, "Whether step k is recorded.");
  }

  /// LoopData.
  void bindData(nb::module_ & m)
  {
    nb::class_<LoopData>(m, "LoopData", "State of one run: plant state, laws' state, held torques, logs, events.")
      .def(nb::init<const LoopModel &, const VectorXd &, const VectorXd &>(), "model"_a, "q0"_a, "v0"_a,
           nb::keep_alive<1, 2>())
      .def_ro("k", &LoopData::k, "The next integration step.")
      .def_prop_ro("status", [](const LoopData & d) { return std::string(loopStatusName(d.status)); })
      .def_prop_ro("ended", &LoopData::ended)
      .def_prop_ro("q", [](const LoopData & d) { return VectorXd(d.q); })
      .def_prop_ro("v", [](const LoopData & d) { return VectorXd(d.v); })
      .def_prop_ro("rows", [](const LoopData & d) { return d.logs.rows; }, "Rows logged so far.")
      .def_prop_ro("events", [](const LoopData & d) { return d.events; })
      .def_prop_ro("n_events", [](const LoopData & d) { return d.events.size(); })
      .def_ro("output_layouts", &LoopData::output_layouts,
              "Per agent: [(name, size)] of its law's internals (the order of _laws.output_layout).")
      .def_prop_ro("active", [](const LoopData & d) { return d.active; }, "Grasps still acting.")
      .def_ro("awaiting", &LoopData::awaiting,
              "External agents: paused at control step k, the readings out, waiting for the commands.")
      .def_ro("steps_accepted", &LoopData::steps_accepted, "Continuous-time control: accepted steps.")
      .def_ro("steps_rejected", &LoopData::steps_rejected, "Continuous-time control: rejected steps.")
      .def_ro("evaluations", &LoopData::evaluations, "Continuous-time control: right-hand-side evaluations.")
      .def_ro("h_min", &LoopData::h_min, "Continuous-time control: smallest accepted step (s).")
      .def_ro("h_max", &LoopData::h_max, "Continuous-time control: largest accepted step (s).")
      .def_prop_ro("blockwise_solves", [](const LoopData & d) { return d.plant_data.blockwise_solves; },
                   "Block-wise chain solves so far.")
      .def_prop_ro("blockwise_fallbacks", [](const LoopData & d) { return d.plant_data.blockwise_fallbacks; },
                   "Block-wise chain solves that fell back to constraintDynamics.");
  }

  /// run, set_noise, logs.
  void bindFunctions(nb::module_ & m)
  {
    m.def("run", &coopmanip::run, "model"_a, "data"_a, "n_steps"_a, nb::call_guard<nb::gil_scoped_release>(),
          "Advance at most n_steps integration steps (the GIL released); True when the run has ended.");
    m.def("reserve", &coopmanip::reserveLogs, "model"_a, "data"_a, "n_steps"_a,
          "Make room in the logs for the next n_steps steps (and a stop's tail): allocates, in bounded "
          "increments; returns the rows reserved. run() allocates nothing.");
    m.def(
      "set_noise",
      [](const LoopModel & mm, LoopData & d, long first, const RowMatrixXd & rows) { setNoise(mm, d, first, rows); },
      "model"_a, "data"_a, "first"_a, "rows"_a,
      "Sensor noise for control instants first, first+1, ...: (rows, noise_width), agent i's q noise at "
      "noise_offset[i], its dq noise right after.");
    m.def(
      "readings",
      [](const LoopData & d) {
        if (!d.awaiting)
          throw std::logic_error("readings: no control instant is awaiting commands");
        nb::list out;
        for (const auto & a : d.agents)
          out.append(a->failed ? nb::none() : nb::cast(std::make_pair(VectorXd(a->qm), VectorXd(a->dqm))));
        return out;
      },
      "data"_a,
      "External agents, while awaiting: per agent its reading (q, dq) at step k (its sensors applied), None for a "
      "failed agent.");
    m.def("set_command", &coopmanip::setCommand, "model"_a, "data"_a, "agent"_a, "tau_cmd"_a, "outputs"_a,
          "External agents: agent's command (N m) and its law's outputs at the pending instant (loop.hpp).");
    m.def("stop_by_agent", &coopmanip::stopByAgent, "model"_a, "data"_a, "agent"_a, "kind"_a, "message"_a,
          "time"_a, "value"_a, "quantity"_a,
          "External agents: agent's law stopped at the pending instant (a ControllerStop's fields); the run stops.");
    m.def("abort_run", &coopmanip::abortRun, "model"_a, "data"_a, "kind"_a, "message"_a, "agent"_a = -1,
          "External agents: end the run at the pending instant with an event (e.g. agent_timeout).");
    m.def(
      "logs", &logsDict,
      "data"_a,
      "The rows logged so far, as new numpy arrays: time, position, quat_wxyz, twist, internal_wrench, "
      "constraint_residual and per agent q, dq, tau_cmd, tau, wrench, internals (T, sum of the layout sizes; NaN "
      "before the agent's first command), has_controller (some logged row has its internals) and "
      "control_stats (over every control call: calls, tau_cmd_peak, saturated, funnel_ratio_max, "
      "velocity_funnel_ratio_max).");
  }
} // namespace

NB_MODULE(_loop, m)
{
  bindEvent(m);
  bindModel(m);
  bindData(m);
  bindFunctions(m);
}
