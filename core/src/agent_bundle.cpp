// Agent bundles (include/coopmanip/agent_bundle.hpp has the format). Reading only: the
// writer is coopmanip_core/bundle.py. No Pinocchio algorithm and no Boost.Serialization
// here (modelFromString lives in src/serialization.cpp).
#include "coopmanip/agent_bundle.hpp"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <fstream>
#include <memory>
#include <optional>
#include <sstream>

#include "coopmanip/serialization.hpp"

namespace coopmanip
{
  using control::format;

  namespace
  {
    /// The format this reader knows (agent_bundle.hpp).
    constexpr int kBundleFormat = 2;

    template<typename T>
    struct TypeTag
    {
      typedef T type;
    };

    bool validName(const std::string & s)
    {
      if (s.empty() || !(std::isalpha(static_cast<unsigned char>(s[0])) || s[0] == '_'))
        return false;
      for (char c : s)
        if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_'))
          return false;
      return true;
    }

    std::string where(const std::string & path, int line)
    {
      return line > 0 ? path + ":" + std::to_string(line) : path;
    }

    std::vector<std::string> splitWords(const std::string & line)
    {
      std::vector<std::string> out;
      std::istringstream in(line);
      std::string w;
      while (in >> w)
        out.push_back(w);
      return out;
    }

    bool parseDouble(const std::string & s, double & x)
    {
      const char * b = s.data();
      const char * e = b + s.size();
      // from_chars takes no leading '+'; accept it as strtod would.
      if (b != e && *b == '+' && (b + 1) != e && *(b + 1) != '-')
        ++b;
      const std::from_chars_result r = std::from_chars(b, e, x);
      return r.ec == std::errc() && r.ptr == e;
    }

    bool parseCount(const std::string & s, int & n)
    {
      const char * b = s.data();
      const char * e = b + s.size();
      const std::from_chars_result r = std::from_chars(b, e, n);
      return r.ec == std::errc() && r.ptr == e && n >= 0;
    }

    std::string readWhole(const std::string & path, const std::string & what)
    {
      std::ifstream in(path, std::ios::binary);
      if (!in)
        throw BundleError(path, "", path + ": cannot open " + what);
      std::ostringstream s;
      s << in.rdbuf();
      return s.str();
    }

    std::string shape(const NamedArray & a)
    {
      return std::to_string(a.rows) + "x" + std::to_string(a.cols);
    }
  } // namespace

  // --- ArrayFile ----------------------------------------------------------------------------

  ArrayFile::ArrayFile(const std::string & path)
  : path_(path)
  {
    std::ifstream in(path);
    if (!in)
      throw BundleError(path, "", path + ": cannot open the array file");
    std::string line;
    int lineno = 0;
    while (std::getline(in, line))
    {
      ++lineno;
      const std::vector<std::string> w = splitWords(line);
      if (w.empty() || w[0][0] == '#')
        continue;
      const std::string & name = w[0];
      if (!validName(name))
        throw BundleError(path, "", where(path, lineno) + ": '" + name + "' is not a field name ([A-Za-z_][A-Za-z0-9_]*)");
      if (index_.count(name))
        throw BundleError(path, name, where(path, lineno) + ": field '" + name + "': repeated (first on line "
                                        + std::to_string(fields_[index_[name]].line) + ")");
      NamedArray a;
      a.name = name;
      a.line = lineno;
      if (w.size() >= 2 && w[1] == "text")
      {
        a.is_text = true;
        a.words.assign(w.begin() + 2, w.end());
      }
      else
      {
        if (w.size() < 3 || !parseCount(w[1], a.rows) || !parseCount(w[2], a.cols))
          throw BundleError(path, name, where(path, lineno) + ": field '" + name
                                          + "': expected 'name rows cols values...' or 'name text words...'");
        const std::size_t n = static_cast<std::size_t>(a.rows) * static_cast<std::size_t>(a.cols);
        if (w.size() - 3 != n)
          throw BundleError(path, name, where(path, lineno) + ": field '" + name + "': " + shape(a) + " needs "
                                          + std::to_string(n) + " values, the line has "
                                          + std::to_string(w.size() - 3));
        a.values.resize(n);
        for (std::size_t i = 0; i < n; ++i)
          if (!parseDouble(w[3 + i], a.values[i]))
            throw BundleError(path, name, where(path, lineno) + ": field '" + name + "': value " + std::to_string(i + 1)
                                            + " '" + w[3 + i] + "' is not a number");
      }
      index_[name] = fields_.size();
      fields_.push_back(std::move(a));
    }
    used_.assign(fields_.size(), false);
  }

  void ArrayFile::fail(const std::string & name, const std::string & why) const
  {
    const auto it = index_.find(name);
    const int line = it == index_.end() ? 0 : fields_[it->second].line;
    throw BundleError(path_, name, where(path_, line) + ": field '" + name + "': " + why);
  }

  const NamedArray & ArrayFile::field(const std::string & name) const
  {
    const auto it = index_.find(name);
    if (it == index_.end())
      fail(name, "missing");
    used_[it->second] = true;
    return fields_[it->second];
  }

  const NamedArray & ArrayFile::numeric(const std::string & name) const
  {
    const NamedArray & a = field(name);
    if (a.is_text)
      fail(name, "expected numbers, got a text field");
    return a;
  }

  double ArrayFile::scalar(const std::string & name) const
  {
    const NamedArray & a = numeric(name);
    if (a.rows != 1 || a.cols != 1)
      fail(name, "expected a scalar (1 1 value), got " + shape(a));
    return a.values[0];
  }

  long ArrayFile::integer(const std::string & name, long lo, long hi) const
  {
    const double x = scalar(name);
    if (!(x == std::floor(x) && x >= double(lo) && x <= double(hi)))
      fail(name, format("expected an integer in [%ld, %ld], got %.17g", lo, hi, x));
    return static_cast<long>(x);
  }

  VectorXd ArrayFile::vector(const std::string & name, int n) const
  {
    const NamedArray & a = numeric(name);
    const int size = a.rows * a.cols;
    if (!(a.rows == 1 || a.cols == 1 || size == 0))
      fail(name, "expected a vector (1 x n or n x 1), got " + shape(a));
    if (n >= 0 && size != n)
      fail(name, "expected " + std::to_string(n) + " values, got " + shape(a));
    VectorXd v(size);
    for (int i = 0; i < size; ++i)
      v[i] = a.values[static_cast<std::size_t>(i)];
    return v;
  }

  MatrixXd ArrayFile::matrix(const std::string & name, int rows, int cols) const
  {
    const NamedArray & a = numeric(name);
    if ((rows >= 0 && a.rows != rows) || a.cols != cols)
      fail(name, "expected " + (rows >= 0 ? std::to_string(rows) : std::string("n")) + "x" + std::to_string(cols)
                   + ", got " + shape(a));
    MatrixXd m(a.rows, a.cols);
    for (int i = 0; i < a.rows; ++i)
      for (int j = 0; j < a.cols; ++j)
        m(i, j) = a.values[static_cast<std::size_t>(i * a.cols + j)];
    return m;
  }

  const std::vector<std::string> & ArrayFile::text(const std::string & name, int count) const
  {
    const NamedArray & a = field(name);
    if (!a.is_text)
      fail(name, "expected a text field ('" + name + " text ...'), got numbers");
    if (count >= 0 && static_cast<int>(a.words.size()) != count)
      fail(name, "expected " + std::to_string(count) + " words, got " + std::to_string(a.words.size()));
    return a.words;
  }

  std::string ArrayFile::choice(const std::string & name, const std::vector<std::string> & choices) const
  {
    const std::string w = text(name, 1)[0];
    std::string list;
    for (const std::string & c : choices)
    {
      if (c == w)
        return w;
      list += (list.empty() ? "" : ", ") + c;
    }
    fail(name, "'" + w + "' is not one of " + list);
  }

  void ArrayFile::checkAllUsed() const
  {
    for (std::size_t i = 0; i < fields_.size(); ++i)
      if (!used_[i])
        throw BundleError(path_, fields_[i].name, where(path_, fields_[i].line) + ": field '" + fields_[i].name
                                                    + "': unknown field (not part of bundle_format 2 for this law)");
  }

  // --- the bundle ---------------------------------------------------------------------------

  namespace
  {
    template<int N>
    Eigen::Matrix<double, N, 1> fixedVector(const ArrayFile & f, const std::string & name)
    {
      return Eigen::Matrix<double, N, 1>(f.vector(name, N));
    }

    void requireFinite(const ArrayFile & f, const std::string & name, const MatrixXd & m)
    {
      if (!m.allFinite())
        f.fail(name, "non-finite value");
    }

    std::shared_ptr<const control::DesiredTrajectoryTable> desiredTable(const ArrayFile & f, double period)
    {
      const double t0 = f.scalar("desired_t0");
      const MatrixXd t = f.matrix("desired_t", -1, 1);
      const int n = static_cast<int>(t.rows());
      if (n == 0)
        f.fail("desired_t", "the desired table has no samples");
      const MatrixXd p = f.matrix("desired_p", n, 3), R = f.matrix("desired_R", n, 9),
                     quat = f.matrix("desired_quat", n, 4), eta = f.matrix("desired_eta", n, 3),
                     eta_dot = f.matrix("desired_eta_dot", n, 3), v = f.matrix("desired_v", n, 6),
                     a = f.matrix("desired_a", n, 6);
      requireFinite(f, "desired_t", t);
      requireFinite(f, "desired_p", p);
      requireFinite(f, "desired_R", R);
      requireFinite(f, "desired_quat", quat);
      requireFinite(f, "desired_eta", eta);
      requireFinite(f, "desired_eta_dot", eta_dot);
      requireFinite(f, "desired_v", v);
      requireFinite(f, "desired_a", a);
      std::vector<control::DesiredState> samples(static_cast<std::size_t>(n));
      for (int k = 0; k < n; ++k)
      {
        control::DesiredState & s = samples[static_cast<std::size_t>(k)];
        s.t = t(k, 0);
        if (std::abs(s.t - (t0 + k * period)) > 1e-9 * period)
          f.fail("desired_t", format("sample %d: t = %.17g s is not desired_t0 + %d control_period", k, s.t, k));
        s.p = p.row(k).transpose();
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j)
            s.R(i, j) = R(k, 3 * i + j);
        s.quat = quat.row(k).transpose();
        s.eta = eta.row(k).transpose();
        s.eta_dot = eta_dot.row(k).transpose();
        s.v = v.row(k).transpose();
        s.a = a.row(k).transpose();
      }
      try
      {
        return std::make_shared<const control::DesiredTrajectoryTable>(t0, period, std::move(samples));
      }
      catch (const std::invalid_argument & e)
      {
        f.fail("desired_t0", e.what());
      }
    }

    control::DistributionSchedule distribution(const ArrayFile & f)
    {
      const MatrixXd starts = f.matrix("epoch_start", -1, 1);
      const int E = static_cast<int>(starts.rows());
      if (E == 0)
        f.fail("epoch_start", "needs at least one epoch (the first starting at -inf)");
      if (!(starts(0, 0) == -INFINITY))
        f.fail("epoch_start", format("the first epoch must start at -inf, got %.17g", starts(0, 0)));
      for (int e = 1; e < E; ++e)
        if (!(std::isfinite(starts(e, 0)) && starts(e, 0) > starts(e - 1, 0)))
          f.fail("epoch_start", format("epoch %d: starts must be finite and increasing", e));
      const MatrixXd B = f.matrix("epoch_B", E, 36);
      requireFinite(f, "epoch_B", B);
      control::DistributionSchedule sched;
      sched.has_internal = f.has("epoch_internal_O");
      MatrixXd internal = MatrixXd::Zero(E, 6);
      if (sched.has_internal)
      {
        internal = f.matrix("epoch_internal_O", E, 6);
        requireFinite(f, "epoch_internal_O", internal);
      }
      for (int e = 0; e < E; ++e)
      {
        control::DistributionEpoch ep;
        ep.start = starts(e, 0);
        for (int i = 0; i < 6; ++i)
          for (int j = 0; j < 6; ++j)
            ep.B(i, j) = B(e, 6 * i + j);
        ep.internal_O = internal.row(e).transpose();
        sched.epochs.push_back(ep);
      }
      return sched;
    }

    control::AgentContext agentContext(const ArrayFile & f, const std::string & model_path, double period)
    {
      const std::string model_text = readWhole(model_path, "the Pinocchio model (model.txt)");
      pinocchio::Model model;
      try
      {
        model = modelFromString(model_text);
      }
      catch (const std::exception & e)
      {
        throw BundleError(model_path, "", model_path + ": " + e.what());
      }
      const std::vector<std::string> & name_words = f.text("arm_name");
      std::string arm_name;
      for (const std::string & w : name_words)
        arm_name += (arm_name.empty() ? "" : " ") + w;
      const std::string task_name = f.text("task_name", 1)[0];
      const VectorXd rows_d = f.vector("task_rows");
      std::vector<int> rows;
      for (Eigen::Index i = 0; i < rows_d.size(); ++i)
      {
        if (!(rows_d[i] == std::floor(rows_d[i]) && rows_d[i] >= 0 && rows_d[i] <= 5))
          f.fail("task_rows", "rows must be integers in 0..5");
        rows.push_back(static_cast<int>(rows_d[i]));
      }
      if (rows.empty())
        f.fail("task_rows", "empty task space");
      const long ee = f.integer("ee_frame_id", 0, long(model.nframes) - 1);
      const double max_condition = f.scalar("max_condition");
      if (!(max_condition > 1.0))
        f.fail("max_condition", "must be > 1");
      ArmModel arm(arm_name, model, static_cast<pinocchio::FrameIndex>(ee), TaskSpace(task_name, rows), max_condition);

      const MatrixXd H = f.matrix("X_EO", 4, 4);
      requireFinite(f, "X_EO", H);
      const Matrix3d R = H.topLeftCorner<3, 3>();
      if (!((R.transpose() * R - Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-9 && R.determinant() > 0.0
            && H.row(3) == Eigen::RowVector4d(0, 0, 0, 1)))
        f.fail("X_EO", "not a homogeneous rigid transform (rotation block orthonormal, last row 0 0 0 1)");
      const SE3 X_EO(R, Vector3d(H.topRightCorner<3, 1>()));
      const Vector3d p_EO_O = fixedVector<3>(f, "p_EO_O");
      const Eigen::Matrix<double, 10, 1> theta_O = fixedVector<10>(f, "theta_O");
      const Vector3d gravity = fixedVector<3>(f, "gravity_W");
      const int index = static_cast<int>(f.integer("agent", 0, 1 << 20));
      std::shared_ptr<const control::DesiredTrajectoryTable> desired;
      if (f.has("desired_t"))
        desired = desiredTable(f, period);
      return control::AgentContext(index, std::move(arm), X_EO, p_EO_O, theta_O, gravity, std::move(desired),
                                   distribution(f));
    }

    /// Reads a law's parameters from the array file, by the names of its declaration.
    struct ArrayReader
    {
      const ArrayFile & f;
      const control::LawDims dims;

      bool present(const char * name, bool * has) const
      {
        const bool p = f.has(name);
        if (has != nullptr)
          *has = p;
        return p || has == nullptr;
      }
      void real(const char * name, double & x, bool * has)
      {
        if (present(name, has))
          x = f.scalar(name);
      }
      void flag(const char * name, bool & x)
      {
        x = f.integer(name, 0, 1) == 1;
      }
      template<typename Vec>
      void vector(const char * name, Vec & x, const char * size, bool * has)
      {
        if (!present(name, has))
          return;
        bool may_be_empty = false;
        const int n = dims.resolve(size, may_be_empty);
        const VectorXd v = f.vector(name);
        if (v.size() != n && !(may_be_empty && v.size() == 0))
          f.fail(name, format("expected %d values (%s), got %ld", n, size, long(v.size())));
        if (!v.allFinite())
          f.fail(name, "non-finite value");
        x = v;
      }
      template<typename E>
      void choice(const char * name, E & x, const char * const * names, int n)
      {
        const std::string w = f.choice(name, std::vector<std::string>(names, names + n));
        for (int i = 0; i < n; ++i)
          if (w == names[i])
            x = static_cast<E>(i);
      }
      void funnels(const char * name, std::vector<control::Funnel> & out)
      {
        const std::string n(name), starts_name = n + "_start";
        const MatrixXd m = f.matrix(name, dims.k, 3);
        const std::vector<std::string> & starts = f.text(starts_name, dims.k);
        const std::vector<std::string> choices(control::kFunnelStartNames, control::kFunnelStartNames + 3);
        out.clear();
        for (int i = 0; i < dims.k; ++i)
        {
          control::Funnel fu{m(i, 0), m(i, 1), m(i, 2), control::FunnelStart::Given};
          const std::string & s = starts[static_cast<std::size_t>(i)];
          const auto it = std::find(choices.begin(), choices.end(), s);
          if (it == choices.end())
            f.fail(starts_name, "word " + std::to_string(i + 1) + " '" + s + "' is not one of given, abs, norm");
          fu.start = static_cast<control::FunnelStart>(it - choices.begin());
          out.push_back(fu);
        }
      }
    };

    /// The law of kind `kind` among L..., read from `f` (BundleError naming an unknown kind).
    template<typename... L>
    BundleLaw readLaw(const ArrayFile & f, const std::string & kind, control::AgentContext & ctx,
                      control::LawList<L...>)
    {
      std::optional<BundleLaw> out;
      const auto one = [&](auto tag) {
        typedef typename decltype(tag)::type Law;
        typedef control::LawTraits<Law> Traits;
        if (out || kind != Traits::kind)
          return;
        typename Traits::Params params;
        ArrayReader r{f, control::LawDims(ctx)};
        Traits::visitParams(params, r);
        try
        {
          out.emplace(Law(std::move(ctx), std::move(params)));
        }
        catch (const std::invalid_argument & e)
        {
          throw BundleError(f.path(), "", f.path() + ": the " + kind + " law refuses this bundle: " + e.what());
        }
      };
      (one(TypeTag<L>()), ...);
      if (!out)
      {
        std::string names;
        ((names += (names.empty() ? "" : ", ") + std::string(control::LawTraits<L>::kind)), ...);
        f.fail("law", "'" + kind + "' is not a compiled law (" + names + ")");
      }
      return std::move(*out);
    }
  } // namespace

  AgentBundle loadAgentBundle(const std::string & directory)
  {
    const std::string dir = directory.empty() ? std::string(".") : directory;
    const std::string sep = dir.back() == '/' ? "" : "/";
    const ArrayFile f(dir + sep + "agent.txt");
    const long version = f.integer("bundle_format", 0, 1 << 20);
    if (version != kBundleFormat)
      f.fail("bundle_format", format("this reader knows bundle_format %d, the file has %ld", kBundleFormat, version));
    const std::string kind = f.text("law", 1)[0];
    const double period = f.scalar("control_period");
    if (!(period > 0.0 && std::isfinite(period)))
      f.fail("control_period", "must be a positive number of seconds");
    const double t_end = f.scalar("t_end");
    control::AgentContext ctx = agentContext(f, dir + sep + "model.txt", period);
    const double t0 = ctx.desired ? ctx.desired->t0 : 0.0;
    if (ctx.desired
        && !(std::isfinite(t_end)
             && std::abs(ctx.desired->t0 + (ctx.desired->size() - 1) * period - t_end) < period * (1.0 + 1e-9)))
      f.fail("t_end", format("%.17g s does not end the desired table (%d samples from %.17g s)", t_end,
                             ctx.desired->size(), ctx.desired->t0));
    double dt = 0.0;
    int every = 0;
    if (f.has("dt") || f.has("control_every"))
    {
      dt = f.scalar("dt");
      every = static_cast<int>(f.integer("control_every", 1, 1 << 30));
      if (!(dt > 0.0 && std::isfinite(dt)) || static_cast<double>(every) * dt != period)
        f.fail("dt", format("%.17g s times control_every %d is not control_period %.17g s", dt, every, period));
    }
    const int agent = ctx.index;
    BundleLaw law = readLaw(f, kind, ctx, control::Laws());
    f.checkAllUsed();
    AgentBundle out{dir, kind, agent, period, t0, t_end, std::move(law)};
    out.dt = dt;
    out.control_every = every;
    return out;
  }
} // namespace coopmanip
