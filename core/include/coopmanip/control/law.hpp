// What every compiled control law is, Pinocchio style: an immutable description (the
// law's struct: its AgentContext, its generated Params and what it derives from them), a
// Data with its state, scratch and outputs, and free functions of (law, data, ...).
//
// A law `L` has, from its Python declaration (coopmanip.control.schema.LawSchema; the
// structs below are generated into coopmanip/control/law_params.hpp by
// core/tools/generate_laws.py at build time):
//
//   LawTraits<L>::Params    gains and offline data, by their Python names
//   LawTraits<L>::Outputs   the logged internals, in order (Data member `out`)
//   LawTraits<L>::State     the continuous state (Data members `state` and its rate `rate`)
//   LawTraits<L>::Data      the law's Data (hand-written): `tau`, `stop`, `out`, `state`, `rate`
//   LawTraits<L>::kind      the scenario's controller.kind
//   visitParams(params, v)  calls, for every parameter in order,
//                             v.real(name, double &, bool * has)
//                             v.vector(name, Eigen vector &, const char * size, bool * has)
//                             v.choice(name, Enum &, const char * const * names, int n)
//                             v.funnels(name, std::vector<Funnel> &)
//                             v.flag(name, bool &)
//                           (`has`: the presence flag of an optional parameter, else nullptr;
//                           `size`: "3", "k", "p", "nq", "nv", a trailing "?" allowing 0)
//   visitOutputs(out, v)    v(name, const double *, size) for every output
//   visitState(state, v)    v(name, double *, size) for every state block
//   funnelRatios(out, pose, velocity)
//
// and the hand-written functions (in the law's header, namespace control):
//
//   L(AgentContext ctx, LawTraits<L>::Params params)   checks sizes (std::invalid_argument)
//   L::createData() / Data(const L &)                  allocates, once
//   bool initialize(const L &, Data &, t0, q0, dq0)
//   bool step(const L &, Data &, t, q, dq)             no heap allocation; false: see data.stop
//   void projectState(const L &, Data &)               optional: keep the state admissible
//   void stateSet(const L &, Data &, bool project)     optional: the integrator set the state
//
// The loop (loop.hpp), the bindings (src/control/bindings.cpp) and the bundle reader
// (agent_bundle.hpp) are written once over `Laws` (law_list.hpp) with these traits.
#pragma once

#include <variant>
#include <vector>

#include "coopmanip/control/common.hpp"
#include "coopmanip/disturbances.hpp"

namespace coopmanip
{
  namespace control
  {
    /// A law's traits (generated per law in law_params.hpp).
    template<typename Law>
    struct LawTraits;

    /// A list of law types (law_list.hpp: `Laws`, every compiled law).
    template<typename... L>
    struct LawList
    {
    };

    /// `Law`: a std::variant of the laws of a LawList; `Data`: of their Data (monostate first).
    template<typename List>
    struct LawVariants;
    template<typename... L>
    struct LawVariants<LawList<L...>>
    {
      typedef std::variant<L...> Law;
      typedef std::variant<std::monostate, typename LawTraits<L>::Data...> Data;
    };

    enum class FunnelStart
    {
      Given,  ///< amplitude = value
      Abs,    ///< amplitude = |e_k(0)| + value
      Norm,   ///< amplitude = ||e(0)|| + value
    };

    /// rho(t) = (base + value) exp(-decay t) + rho_inf (coopmanip.control.ppc.Funnel).
    struct Funnel
    {
      double value = 0.0, decay = 1.0, rho_inf = 1.0;
      FunnelStart start = FunnelStart::Given;

      double amplitude(double e0_k, double e0_norm) const;
    };

    /// The names of FunnelStart, in order ("given", "abs", "norm").
    extern const char * const kFunnelStartNames[3];

    /// An agent's dimensions, which a parameter's size may name: task coordinates k, the
    /// arm's nq and nv, its inertial parameters p.
    struct LawDims
    {
      int k = 0, nq = 0, nv = 0, p = 0;

      explicit LawDims(const AgentContext & ctx);
      /// The entries of a parameter of size `size` ("3", "k", "p", "nq", "nv"; a trailing
      /// "?" sets `may_be_empty`); std::invalid_argument for another text.
      int resolve(const char * size, bool & may_be_empty) const;
    };

    /// A law without a projection of its state: nothing to do.
    template<typename Law, typename Data>
    void projectState(const Law &, Data &)
    {
    }

    /// The integrator wrote `d.state` (continuous-time control: the law's state is the
    /// integrator's); `project`: an accepted point, kept admissible. A law with discrete
    /// updates of its own overloads this to drop a pending one.
    template<typename Law, typename Data>
    void stateSet(const Law & law, Data & d, bool project)
    {
      if (project)
        projectState(law, d);
    }
  } // namespace control
} // namespace coopmanip
