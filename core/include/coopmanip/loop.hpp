// The whole sampled-data loop in C++ (mirror of coopmanip/sim/runner.py: simulate, with
// sim/agents.py AgentBank, sim/sensors.py Sensors, sim/recorder.py Recorder and
// sim/events.py EventLog, on the Pinocchio engine).
//
// Pinocchio's habits: an immutable LoopModel (the plant, the agents' laws, the run's
// settings) and a LoopData (the state, the laws' state, the held torques, the sensor
// delay buffers, the preallocated logs and the events), created once; then
// run(model, data, n) advances at most n integration steps and returns whether the run
// has ended, so that a caller can run it in chunks. No heap allocation per step once the
// data exist (event messages, a release's new active set and what Pinocchio 4.1's
// constraintDynamics allocates internally excepted).
//
// Per integration step k (t = k dt), exactly as the Python loop:
//   1. failures due (time <= t + 1e-12, in time order): the agent commands zero torque from
//      now on; `release` also removes its grasp constraint; an `agent_failure` event;
//   2. every `control_every` steps, every working agent in order reads its sensors (noise,
//      encoder rounding, 0 or 1 sample delay), is initialized at k = 0 with that reading,
//      computes its command (a stop ends the run: `controller_stop` or
//      `singular_configuration`; a non-finite command is a `controller_stop` on "tau_cmd"),
//      which is saturated per joint (unless `saturate` is false) and held;
//   3. one plant step (RK4 or semi-implicit Euler, projection), the paper's disturbances
//      evaluated at every stage; a non-finite state ends the run (`non_finite`);
//   4. on logged steps, the state at t with the step's grasp wrenches is recorded; the first
//      constraint residual above the drift tolerance is a `constraint_drift` event.
//
// Random and offline inputs come from Python: the sensor noise (set_noise, drawn there from
// the Sensors generator in its order), the desired trajectory (the laws' tables), the
// disturbances' frequencies and phases, the distribution matrix G_M^+ at R = I.
//
// External agents (settings.external; coopmanip.ros2, the agents in their own processes):
// step 2 is split at the control instant. run() reads every working agent's sensors (the
// same Sensors code) and returns with data.awaiting set; the caller hands the readings
// (readings) to the agents and gives back each working agent's command with its law's
// outputs (setCommand), or its stop (stopByAgent), or ends the run (abortRun), then calls
// run() again, which holds the commands and steps on exactly as with the laws inside. The
// model still holds one law per agent: only to read the outputs the agents report (their
// layout, the funnel ratios); it never steps them.
#pragma once

#include <limits>

#include <memory>
#include <string>
#include <variant>
#include <vector>

#include "coopmanip/integrate.hpp"
#include "coopmanip/control/law_list.hpp"

namespace coopmanip
{
  /// One agent's law: any compiled law of coopmanip.control (control::Laws, law_list.hpp).
  typedef control::LawVariants<control::Laws>::Law AgentLaw;

  /// The law's state and scratch (monostate only before construction).
  typedef control::LawVariants<control::Laws>::Data AgentLawData;

  /// Row-major (T, n) logs: numpy's layout.
  typedef Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> RowMatrixXd;

  enum class FailureMode
  {
    Limp,    ///< zero torque, still grasping
    Release  ///< zero torque and the grasp constraint removed
  };

  /// AgentFailure: agent `agent` fails at `time` (s).
  struct LoopFailure
  {
    double time;
    int agent;
    FailureMode mode;
  };

  /// SensorModel without the generator: the noise itself is drawn in Python.
  struct LoopSensors
  {
    bool noise_q = false;            ///< noise_q_std > 0: q gets the provided noise
    bool noise_dq = false;           ///< noise_dq_std > 0: dq gets the provided noise
    double encoder_resolution = 0.0; ///< rad, 0 = ideal
    int delay_samples = 0;           ///< 0 or 1
  };

  /// The run's settings (SimulationConfig, resolved).
  struct LoopSettings
  {
    double dt = 1e-3;
    int control_every = 1;
    long n_steps = 0;
    Scheme scheme = Scheme::RK4;
    bool project = true;
    bool saturate = true;
    std::vector<VectorXd> torque_limits;  ///< one per agent (arm nv), N m
    int log_every = 1;
    double log_dense_until = 0.0;
    double drift_tolerance = 1e-6;
    std::vector<LoopFailure> failures;    ///< in time order (a stable sort of the config's)
    LoopSensors sensors;
    /// Continuous-time control (SimulationConfig.control = "continuous", continuous.cpp):
    /// the laws at every stage of Dormand-Prince 5(4) under rtol, atol; dt is the logging
    /// grid and the first trial step, n_steps the grid intervals; ideal sensors only.
    bool continuous = false;
    double rtol = 1e-6, atol = 1e-8;
    /// The agents' commands come from outside (see the top of this file); sampled control only.
    bool external = false;
  };

  /// Immutable description of one run (Python: the arguments of simulate).
  struct LoopModel
  {
    PlantModel plant;
    std::vector<AgentLaw> agents;  ///< one per plant agent, in order
    Forcing disturbances;          ///< the paper's disturbances (tau_held unused)
    MatrixXd distribution0;        ///< G_M^+ at R = I (6N x 6): the logged internal wrench
    LoopSettings settings;

    // Derived.
    long n_logged;                       ///< rows of the logs (SimulationConfig.logged_rows)
    long dense_end;                      ///< the first step k with k dt >= log_dense_until
    std::vector<int> noise_offset;       ///< agent i's q noise at columns [off, off+nq), dq after
    int noise_width;                     ///< sum of nq + nv

    /// Checks sizes and agents (std::invalid_argument).
    LoopModel(PlantModel plant, std::vector<AgentLaw> agents, Forcing disturbances,
              MatrixXd distribution0, LoopSettings settings);

    int nAgents() const { return plant.nAgents(); }
    bool logged(long k) const;
    /// The logged steps among [first, end), counted in closed form (no loop over the steps).
    long loggedBetween(long first, long end) const;
  };

  /// One reported event (Python: coopmanip.io.results.Event).
  struct LoopEvent
  {
    double time;
    std::string kind;
    std::string message;
    int agent = -1;
    bool has_value = false;  ///< Python value None when false
    double value = 0.0;
    std::string quantity;
  };

  enum class LoopStatus
  {
    Running,
    Completed,
    Stopped,
    Diverged
  };

  const char * loopStatusName(LoopStatus s);

  /// One agent's side of the loop (AgentBank and Sensors, per agent).
  struct LoopAgent
  {
    AgentLawData law_data;
    bool failed = false;
    VectorXd qm, dqm;            ///< the reading handed to the law
    VectorXd prev_q, prev_dq;    ///< delay buffer (delay_samples = 1)
    bool has_prev = false;
    VectorXd tau_cmd, tau;       ///< commanded, applied (held)
    VectorXd internals;          ///< the law's outputs of its last step (output layout)
    bool has_internals = false;
    // Over every control call (Python: coopmanip.sim.agents.ControlStats).
    long calls = 0;
    VectorXd tau_cmd_peak;       ///< max |tau_cmd| per joint (N m)
    long saturated = 0;          ///< joint commands beyond the torque limit
    double funnel_ratio_max = std::numeric_limits<double>::quiet_NaN();           ///< max |e_s| / rho_s
    double velocity_funnel_ratio_max = std::numeric_limits<double>::quiet_NaN();  ///< max |e_v| / rho_v
  };

  /// The logs, preallocated for n_logged rows; `rows` filled so far.
  struct LoopLogs
  {
    long rows = 0;
    VectorXd time, residual;
    RowMatrixXd position, quat_wxyz, twist, internal_wrench;
    std::vector<RowMatrixXd> q, dq, tau_cmd, tau, wrench, internals;
    /// Per agent: some logged row has its internals (Python: the recorder has the names).
    std::vector<bool> internals_logged;
  };

  /// The unlogged steps kept for a stop (Recorder.keep), a ring of `capacity()` rows in flat
  /// storage: a few large blocks allocated at once (no per-step allocation, and no per-entry
  /// allocation however long the ring), each row what the recorder would log at its `t`.
  struct LoopTail
  {
    VectorXd t;
    RowMatrixXd q, v, wrench_E;         ///< wrench_E: the N x 6 stack row-major in 6N columns
    RowMatrixXd tau_cmd, tau, internals;  ///< agents side by side (columns col_nv, col_w)
    Eigen::Matrix<bool, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> has_internals;
    std::vector<Eigen::Index> col_nv, col_w;  ///< agent i's first column in tau / internals
    std::size_t next = 0, count = 0;

    std::size_t capacity() const { return static_cast<std::size_t>(t.size()); }
  };

  /// TAIL_PERIODS (coopmanip/sim/recorder.py): control periods before a stop logged at every step.
  constexpr int kTailPeriods = 50;

  /// State of one run; not copyable (PlantData is not).
  struct LoopData
  {
    LoopData(const LoopModel & model, const VectorXd & q0, const VectorXd & v0);
    LoopData(const LoopData &) = delete;
    LoopData & operator=(const LoopData &) = delete;

    long k = 0;                        ///< next integration step
    LoopStatus status = LoopStatus::Running;
    VectorXd q, v;                     ///< plant state at t = k dt
    PlantData plant_data;
    Forcing forcing;                   ///< tau_held: the applied torques
    std::vector<std::unique_ptr<LoopAgent>> agents;
    std::size_t next_failure = 0;
    std::vector<bool> active;          ///< grasps still acting
    RowMatrixXd noise;                 ///< sensor noise rows for control instants noise_first...
    long noise_first = 0;
    LoopLogs logs;
    std::vector<LoopEvent> events;
    bool drifting = false;
    bool fell_back = false;            ///< a solver_fallback event was recorded
    /// Per agent: [(name, size)] of its law's outputs after tau (the Python
    /// ControlOutput.internals, in the order of coopmanip_core._laws.output_layout).
    std::vector<std::vector<std::pair<std::string, int>>> output_layouts;
    // scratch of the recorder
    VectorXd u0;
    /// The unlogged steps of the last kTailPeriods control periods (a ring), logged when the run
    /// stops or diverges; the logs have room for them.
    LoopTail tail;
    bool tail_logged = false;

    // Continuous-time control (continuous.cpp; Python: coopmanip/sim/continuous.py).
    double t = 0.0;                    ///< time of (q, v): the grid's k dt or a failure's time
    VectorXd x;                        ///< the laws' continuous states, agent after agent
    std::vector<Eigen::Index> x_start, x_size;
    bool continuous_started = false;
    double h = 0.0;                    ///< next trial step (s)
    long steps_accepted = 0, steps_rejected = 0, evaluations = 0;
    double h_min = std::numeric_limits<double>::infinity(), h_max = 0.0;
    LoopEvent stage_stop;              ///< a law's stop at a stage, not yet the run's

    // External agents (settings.external).
    bool awaiting = false;             ///< paused at control step k: the readings are out
    std::vector<bool> commanded;       ///< per agent: its command for step k was given
    RowMatrixXd K;                     ///< (7, ny) Dormand-Prince stages, ny = 2 nv + nx
    VectorXd y0, y1, ys, err, cq, q_start, ys_dq, cv;

    bool ended() const { return status != LoopStatus::Running; }
  };

  /// Continuous-time control (settings.continuous): advance at most `n_intervals` intervals
  /// of the logging grid; true when the run has ended. `run` dispatches here.
  bool runContinuous(const LoopModel & model, LoopData & data, long n_intervals);

  /// Advance at most `n_steps` integration steps; true when the run has ended (completed,
  /// stopped or diverged; see data.status and data.events). Throws std::out_of_range when
  /// sensor noise is needed for a control instant set_noise did not provide (or a law's t is
  /// off its table); after an exception the data is not meant to be run further.
  bool run(const LoopModel & model, LoopData & data, long n_steps);

  /// Make room in the logs for what the next `n_steps` steps may log (and the tail a stop
  /// appends): allocates, in bounded increments, outside `run` (which allocates nothing);
  /// returns the rows reserved. The constructor reserves none beyond the tail.
  long reserveLogs(const LoopModel & model, LoopData & data, long n_steps);

  /// Sensor noise for the control instants first, first + 1, ... (rows, model.noise_width
  /// columns: agent i's q noise at noise_offset[i], its dq noise after it); replaces the
  /// previous rows. Allocates (once per call, not per step).
  void setNoise(const LoopModel & model, LoopData & data, long first, const RowMatrixXd & rows);

  // --- external agents (settings.external) -------------------------------------------------
  // While data.awaiting, agents[i]->qm and ->dqm hold working agent i's reading at step k
  // (t = k dt); a failed agent gets no reading and gives no command. std::logic_error when
  // called while not awaiting (or twice for one agent), std::invalid_argument on sizes.

  /// Agent i's command `tau_cmd` (N m, arm nv) at the pending control instant, with its law's
  /// outputs (`outputs`: the internals of its step, in output layout order) for the logs and
  /// the funnel ratios: checked, counted, saturated and held exactly as the loop does with the
  /// law inside. A non-finite command stops the run as there (controller_stop on "tau_cmd").
  void setCommand(const LoopModel & model, LoopData & data, int agent, const VectorXd & tau_cmd,
                  const VectorXd & outputs);

  /// Agent i's law stopped at the pending instant: the run stops with the event the loop records
  /// for that stop (`kind` a ControllerStop kind name: "singular_configuration" gives a
  /// singular_configuration event, any other a controller_stop at `time` with `value`, `quantity`,
  /// `message`; "non_finite_command" the loop's non-finite command stop).
  void stopByAgent(const LoopModel & model, LoopData & data, int agent, const std::string & kind,
                   const std::string & message, double time, double value, const std::string & quantity);

  /// End the run at the pending instant with event `kind` (e.g. "agent_timeout": no command came)
  /// at t = k dt, naming `agent` (-1: none); status stopped, the stop's tail logged.
  void abortRun(const LoopModel & model, LoopData & data, const std::string & kind, const std::string & message,
                int agent);
} // namespace coopmanip
