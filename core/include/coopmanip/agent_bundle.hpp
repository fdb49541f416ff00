// Agent bundles: one agent's control law, saved to a directory by Python
// (coopmanip.sim.compiled.export_agent_bundle, `coopmanip export-bundle`) and loaded here
// without Python, for a user's own C++ real-time loop. The loaded law is any compiled law of
// coopmanip/control/ (control::Laws), identical to what coopmanip.sim.compiled builds from
// the same Python controller: use it as
//
//   coopmanip::AgentBundle b = coopmanip::loadAgentBundle("bundle/agent0");
//   std::visit([&](const auto & law) {
//     auto data = law.createData();                  // allocates, once
//     coopmanip::control::initialize(law, data, t0, q0, dq0);
//     every control instant t = t0 + k T (the bundle's grid):
//       if (!coopmanip::control::step(law, data, t, q, dq)) -> data.stop says why
//       data.tau: the joint torques (no heap allocation once data exists)
//   }, b.law);
//
// or, knowing the law: `const control::AdaptiveController & law = b.get<control::AdaptiveController>();`.
// The agent sees only (t, q_i, qdot_i); t must lie on the bundle's control grid
// t0 + k control_period, t <= t_end (std::out_of_range otherwise).
//
// ## Directory layout
//
//   model.txt   the arm's Pinocchio model, pinocchio.Model.saveToString() text (base
//               placement folded in, armature included), loaded with modelFromString
//   agent.txt   the named numeric arrays below
//
// ## agent.txt format (version 2)
//
// One field per line; blank lines and lines starting with '#' are ignored. Tokens are
// separated by blanks.
//
//   name rows cols v_1 ... v_{rows*cols}    a numeric array, row-major; rows or cols may be 0
//   name text word ...                      a text field: the words after "text" (may be none)
//
// Numbers are decimal (std::from_chars, locale-independent), "inf", "-inf" and "nan"
// included; the Python writer writes repr(float), which round-trips every double exactly,
// so the C++ law gets bit-identical data. A vector of n may be written n x 1 or 1 x n.
// Every field must be known, appear once and have its size (k = task dimension = length
// of task_rows, p = 10 * bodies + nv = the arm's parameter count, n = desired-table
// samples, E = load-distribution epochs); errors name the file, the line and the field
// (BundleError).
//
// Every bundle:
//   bundle_format 1 1 2                  the format version (2)
//   law text KIND                        the law's controller.kind (adaptive, ppc, ...)
//   agent 1 1 i                          the agent index
//   arm_name text NAME                   the arm's name (messages only)
//   task_name text spatial|planar_xz_pitch|...
//   task_rows 1 k                        rows (0..5) of [linear; angular] the task controls
//   ee_frame_id 1 1                      the end-effector frame of model.txt
//   max_condition 1 1                    1-norm condition number refused as singular
//   X_EO 4 4                             the grasp: object frame in the end-effector frame
//   p_EO_O 1 3                           O from E, object axes
//   theta_O 1 10                         the context's object parameters
//   gravity_W 1 3                        m/s^2, world
//   control_period 1 1                   s, the grid of the desired table
//   dt 1 1, control_every 1 1            optional: the plant step (s) and steps per control
//                                        period of the run it was exported from
//                                        (control_period = control_every dt); control
//                                        instant k is then at t = (k control_every) dt, the
//                                        exact double the in-process loop passes (AgentBundle::instant)
//   t_end 1 1                            s, the last grid time the table covers (informative)
//   desired_t0 1 1                       s, first grid time
//   desired_t n 1                        s, t0 + k control_period
//   desired_p n 3, desired_R n 9 (row-major), desired_quat n 4 (scalar-first, w >= 0),
//   desired_eta n 3, desired_eta_dot n 3, desired_v n 6, desired_a n 6
//                                        trajectory.sample(t_k) (DesiredState fields)
//                                        (absent for a law that needs no trajectory)
//   epoch_start E 1                      s, announced-failure epochs; the first is -inf
//   epoch_B E 36                         B_i per epoch (6x6 row-major, object axes)
//   epoch_internal_O E 6                 optional: the internal-wrench term per epoch
//                                        (object axes); absent when none was asked for
// and the law's parameters (its gains and offline data), each under its name in the law's
// Python declaration (LawSchema; `coopmanip laws` and docs/controllers.md list them):
//   a number                NAME 1 1 x
//   a vector of n           NAME 1 n x_1 ... x_n     (n of the declared size; absent when optional and unset)
//   a choice                NAME text WORD
//   funnels (k of them)     NAME k 3 (value decay rho_inf per row) and NAME_start text W_1 .. W_k
//   a flag                  NAME 1 1 0|1
#pragma once

#include <map>
#include <stdexcept>
#include <string>
#include <variant>
#include <vector>

#include "coopmanip/control/law_list.hpp"

namespace coopmanip
{
  /// A bundle that cannot be read: `file` (the path), `field` (empty when the file as a
  /// whole is at fault); what() is "<file>:<line>: field '<field>': <why>".
  class BundleError : public std::runtime_error
  {
  public:
    BundleError(const std::string & file, const std::string & field, const std::string & what)
    : std::runtime_error(what)
    , file(file)
    , field(field)
    {
    }
    std::string file, field;
  };

  /// One field of an array file: a numeric array (row-major) or a text field.
  struct NamedArray
  {
    std::string name;
    int line = 0;
    bool is_text = false;
    int rows = 0, cols = 0;
    std::vector<double> values;       ///< rows * cols numbers (numeric fields)
    std::vector<std::string> words;   ///< the words (text fields)
  };

  /// The fields of one array file (format above), in file order, with typed look-ups
  /// that throw BundleError naming the file, line and field.
  class ArrayFile
  {
  public:
    /// Reads and parses `path` (BundleError on a missing file, a malformed line, a repeated name).
    explicit ArrayFile(const std::string & path);

    const std::string & path() const { return path_; }
    bool has(const std::string & name) const { return index_.count(name) != 0; }
    const NamedArray & field(const std::string & name) const;  ///< BundleError when absent

    double scalar(const std::string & name) const;
    /// An integral scalar in [lo, hi].
    long integer(const std::string & name, long lo, long hi) const;
    /// n values (n < 0: any) written n x 1 or 1 x n.
    VectorXd vector(const std::string & name, int n = -1) const;
    /// rows x cols (rows < 0: any number of rows).
    MatrixXd matrix(const std::string & name, int rows, int cols) const;
    /// The words of a text field; `count` >= 0 demands that many.
    const std::vector<std::string> & text(const std::string & name, int count = -1) const;
    /// One word among `choices` (BundleError listing them otherwise).
    std::string choice(const std::string & name, const std::vector<std::string> & choices) const;

    /// BundleError for the first field no look-up asked for (an unknown field).
    void checkAllUsed() const;
    /// BundleError naming `name` (and its line when present).
    [[noreturn]] void fail(const std::string & name, const std::string & why) const;

    const std::vector<NamedArray> & fields() const { return fields_; }

  private:
    const NamedArray & numeric(const std::string & name) const;

    std::string path_;
    std::vector<NamedArray> fields_;
    std::map<std::string, std::size_t> index_;
    mutable std::vector<bool> used_;
  };

  /// Any compiled law (control::Laws).
  typedef control::LawVariants<control::Laws>::Law BundleLaw;

  /// A loaded agent bundle: the law and the grid its table covers.
  struct AgentBundle
  {
    std::string directory;
    std::string kind;       ///< the law's controller.kind
    int agent;              ///< the agent index
    double control_period;  ///< s
    double t0, t_end;       ///< s, first and last time of the desired table (0 without one)
    BundleLaw law;
    double dt = 0.0;        ///< s, the exporting run's plant step (0: not in the bundle)
    int control_every = 0;  ///< its plant steps per control period (0: not in the bundle)

    /// The time (s) of control instant k counted from the start: t0 + (k control_every) dt
    /// when the bundle has its run's grid (exactly the loop's time), else t0 + k control_period.
    double instant(long k) const
    {
      if (control_every > 0)
        return t0 + static_cast<double>(k * control_every) * dt;
      return t0 + static_cast<double>(k) * control_period;
    }

    /// The law as `L` (BundleError when the bundle holds another law).
    template<typename L>
    const L & get() const
    {
      if (const L * l = std::get_if<L>(&law))
        return *l;
      throw BundleError(directory, "law", directory + ": the bundle holds the " + kind + " law, not the "
                                            + control::LawTraits<L>::kind + " law");
    }
  };

  /// Reads `directory`/model.txt and `directory`/agent.txt (format above). Throws
  /// BundleError on any bad input, including sizes the law's constructor refuses.
  AgentBundle loadAgentBundle(const std::string & directory);
} // namespace coopmanip
