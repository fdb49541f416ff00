// realtime_agent: one agent's compiled law in a plain C++ real-time loop, no Python.
//
//   realtime_agent BUNDLE_DIR SENSOR_FILE TORQUE_FILE [--no-pace] [--duration S]
//                  [--warmup N] [--realtime]
//
// BUNDLE_DIR   an agent bundle (`coopmanip export-bundle`; format in
//              include/coopmanip/agent_bundle.hpp), any compiled law
// SENSOR_FILE  one row per control instant: t q_1..q_nq dq_1..dq_nv (the agent's own
//              readings; blank lines and '#' lines ignored), t on the bundle's grid
// TORQUE_FILE  written after the run: one row per step, t tau_1..tau_nv (%.17g)
//
// The law is initialized with the first row, then stepped at every row (as coopmanip's
// sampled-data loop does). Paced (default): step k is released at start + k T with
// T = the bundle's control period (1 kHz for 1 ms), std::chrono::steady_clock and
// std::this_thread::sleep_until on an absolute grid (no drift); --no-pace runs the steps
// back to back. --duration S stops after the rows with t <= t_first + S. --warmup N runs
// N untimed steps on the first reading before the loop (warm caches), then initializes the
// law again (initialize resets all of its state: the run is unchanged). --realtime asks for
// mlockall (every page resident, no page fault in the loop) and SCHED_FIFO priority 80
// (a warning when not permitted).
//
// Prints (one "key value" line each) the median and worst step time (microseconds,
// measured around step() only: median_step_us, worst_step_us, worst_step_index), the
// number of deadline misses (deadline_misses: paced, steps that finished after the next
// release start + (k+1) T; not paced, steps that took longer than T) and, paced, the worst
// lateness of a wake-up after its release (worst_wakeup_late_us).
// Exit status: 0 done, 1 bad input, 2 the law stopped (its message is printed).
#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <sched.h>
#include <sys/mman.h>

#include "coopmanip/agent_bundle.hpp"

namespace
{
  using namespace coopmanip;
  typedef std::chrono::steady_clock Clock;

  struct Options
  {
    std::string bundle, sensors, torques;
    bool pace = true, realtime = false;
    double duration = INFINITY;
    long warmup = 0;
  };

  [[noreturn]] void usage(const char * why)
  {
    std::fprintf(stderr,
                 "realtime_agent: %s\nusage: realtime_agent BUNDLE_DIR SENSOR_FILE TORQUE_FILE [--no-pace] "
                 "[--duration S] [--warmup N] [--realtime]\n",
                 why);
    std::exit(1);
  }

  Options parse(int argc, char ** argv)
  {
    Options o;
    std::vector<std::string> pos;
    for (int i = 1; i < argc; ++i)
    {
      const std::string a = argv[i];
      if (a == "--no-pace")
        o.pace = false;
      else if (a == "--realtime")
        o.realtime = true;
      else if (a == "--duration")
      {
        if (i + 1 >= argc)
          usage("--duration needs a number of seconds");
        char * end = nullptr;
        o.duration = std::strtod(argv[++i], &end);
        if (end == argv[i] || *end != '\0' || !(o.duration >= 0))
          usage("--duration needs a non-negative number of seconds");
      }
      else if (a == "--warmup")
      {
        if (i + 1 >= argc)
          usage("--warmup needs a number of steps");
        char * end = nullptr;
        o.warmup = std::strtol(argv[++i], &end, 10);
        if (end == argv[i] || *end != '\0' || o.warmup < 0)
          usage("--warmup needs a non-negative number of steps");
      }
      else if (a == "-h" || a == "--help")
        usage("one agent's law from a bundle, stepped on recorded readings");
      else if (a.size() > 1 && a[0] == '-')
        usage(("unknown option " + a).c_str());
      else
        pos.push_back(a);
    }
    if (pos.size() != 3)
      usage("need BUNDLE_DIR SENSOR_FILE TORQUE_FILE");
    o.bundle = pos[0];
    o.sensors = pos[1];
    o.torques = pos[2];
    return o;
  }

  /// Rows of `cols` numbers, row-major.
  std::vector<double> readRows(const std::string & path, int cols)
  {
    std::ifstream in(path);
    if (!in)
      throw std::runtime_error(path + ": cannot open the sensor file");
    std::vector<double> out;
    std::string line;
    int lineno = 0;
    while (std::getline(in, line))
    {
      ++lineno;
      std::istringstream s(line);
      std::string w;
      int n = 0;
      while (s >> w)
      {
        if (n == 0 && w[0] == '#')
          break;
        char * end = nullptr;
        const double x = std::strtod(w.c_str(), &end);
        if (*end != '\0')
          throw std::runtime_error(path + ":" + std::to_string(lineno) + ": '" + w + "' is not a number");
        out.push_back(x);
        ++n;
      }
      if (n != 0 && n != cols)
        throw std::runtime_error(path + ":" + std::to_string(lineno) + ": " + std::to_string(n)
                                 + " numbers, expected " + std::to_string(cols) + " (t, q, dq)");
    }
    if (out.empty())
      throw std::runtime_error(path + ": no readings");
    return out;
  }

  template<typename Law>
  int run(const Options & o, const AgentBundle & b, const Law & law)
  {
    const int nq = law.ctx.arm.nq(), nv = law.ctx.arm.nv(), cols = 1 + nq + nv;
    const std::vector<double> rows = readRows(o.sensors, cols);
    std::size_t n = rows.size() / static_cast<std::size_t>(cols);
    const double t_first = rows[0];
    for (std::size_t k = 0; k < n; ++k)
      if (rows[k * static_cast<std::size_t>(cols)] > t_first + o.duration + 1e-9)
      {
        n = k;
        break;
      }

    // Everything the loop touches exists before it starts: no allocation inside.
    auto data = law.createData();
    std::vector<double> tau(n * static_cast<std::size_t>(nv));
    std::vector<double> step_ns(n);
    auto q = [&](std::size_t k) { return Eigen::Map<const VectorXd>(&rows[k * cols + 1], nq); };
    auto dq = [&](std::size_t k) { return Eigen::Map<const VectorXd>(&rows[k * cols + 1 + nq], nv); };

    if (o.realtime)
    {
      if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0)
        std::fprintf(stderr, "realtime_agent: warning: mlockall failed (%s)\n", std::strerror(errno));
      sched_param sp{};
      sp.sched_priority = 80;
      if (sched_setscheduler(0, SCHED_FIFO, &sp) != 0)
        std::fprintf(stderr, "realtime_agent: warning: SCHED_FIFO not permitted (%s)\n", std::strerror(errno));
    }

    for (long w = 0; w < o.warmup; ++w)
      if (!control::initialize(law, data, rows[0], q(0), dq(0)) || !control::step(law, data, rows[0], q(0), dq(0)))
        break;  // the real start below reports why
    if (!control::initialize(law, data, rows[0], q(0), dq(0)))
    {
      std::fprintf(stderr, "realtime_agent: the law cannot start: %s\n", data.stop.message.c_str());
      return 2;
    }

    const Clock::duration period =
      std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(b.control_period));
    long misses = 0;
    Clock::duration worst_late = Clock::duration::zero();
    std::size_t done = 0;
    bool stopped = false;
    Clock::time_point release = Clock::now() + period;
    for (std::size_t k = 0; k < n; ++k)
    {
      if (o.pace)
      {
        std::this_thread::sleep_until(release);
      }
      const Clock::time_point t0 = Clock::now();
      const bool ok = control::step(law, data, rows[k * cols], q(k), dq(k));
      const Clock::time_point t1 = Clock::now();
      step_ns[k] = double(std::chrono::duration_cast<std::chrono::nanoseconds>(t1 - t0).count());
      if (!ok)
      {
        stopped = true;
        break;
      }
      std::copy(data.tau.data(), data.tau.data() + nv, &tau[k * nv]);
      ++done;
      if (o.pace)
      {
        worst_late = std::max(worst_late, t0 - release);
        if (t1 > release + period)
          ++misses;
        release += period;
      }
      else if (t1 - t0 > period)
        ++misses;
    }

    std::FILE * out = std::fopen(o.torques.c_str(), "w");
    if (out == nullptr)
    {
      std::fprintf(stderr, "realtime_agent: cannot write %s\n", o.torques.c_str());
      return 1;
    }
    std::fprintf(out, "# t tau_1..tau_%d of agent %d (%s law), one row per step\n", nv, b.agent,
                 b.kind.c_str());
    for (std::size_t k = 0; k < done; ++k)
    {
      std::fprintf(out, "%.17g", rows[k * cols]);
      for (int j = 0; j < nv; ++j)
        std::fprintf(out, " %.17g", tau[k * nv + j]);
      std::fputc('\n', out);
    }
    std::fclose(out);

    const std::size_t timed = done + (stopped ? 1 : 0);
    std::vector<double> sorted(step_ns.begin(), step_ns.begin() + static_cast<long>(timed));
    std::sort(sorted.begin(), sorted.end());
    const double median = sorted.empty() ? 0.0
                          : (sorted.size() % 2 ? sorted[sorted.size() / 2]
                                               : 0.5 * (sorted[sorted.size() / 2 - 1] + sorted[sorted.size() / 2]));
    std::printf("realtime_agent: agent %d (%s law, %s), %zu steps at %.6g Hz, %s\n", b.agent, b.kind.c_str(),
                law.ctx.arm.name.c_str(), done, 1.0 / b.control_period, o.pace ? "paced" : "not paced");
    std::printf("median_step_us %.3f\n", median * 1e-3);
    std::printf("worst_step_us %.3f\n", (sorted.empty() ? 0.0 : sorted.back()) * 1e-3);
    std::printf("worst_step_index %ld\n",
                timed ? long(std::max_element(step_ns.begin(), step_ns.begin() + long(timed)) - step_ns.begin()) : -1L);
    std::printf("deadline_misses %ld\n", misses);
    if (o.pace)
      std::printf("worst_wakeup_late_us %.3f\n",
                  double(std::chrono::duration_cast<std::chrono::nanoseconds>(worst_late).count()) * 1e-3);
    std::printf("torques %s\n", o.torques.c_str());
    if (stopped)
    {
      std::fprintf(stderr, "realtime_agent: the law stopped at t = %.17g s: %s\n", rows[done * cols],
                   data.stop.message.c_str());
      return 2;
    }
    return 0;
  }
} // namespace

int main(int argc, char ** argv)
{
  const Options o = parse(argc, argv);
  try
  {
    const AgentBundle b = loadAgentBundle(o.bundle);
    return std::visit([&](const auto & law) { return run(o, b, law); }, b.law);
  }
  catch (const std::exception & e)
  {
    std::fprintf(stderr, "realtime_agent: %s\n", e.what());
    return 1;
  }
}
