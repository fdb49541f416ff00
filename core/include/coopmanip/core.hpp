// The whole C++ API of coopmanip-core: the per-arm terms, the plant, its disturbances and
// integration, every compiled control law (control/law_list.hpp lists them; each law's
// parameters and traits are generated from its Python declaration into
// control/law_params.hpp), the sampled-data loop and agent bundles. core/README.md has the map.
#pragma once

#include "coopmanip/fwd.hpp"
#include "coopmanip/task.hpp"
#include "coopmanip/arm.hpp"
#include "coopmanip/plant.hpp"
#include "coopmanip/blockwise.hpp"
#include "coopmanip/disturbances.hpp"
#include "coopmanip/integrate.hpp"
#include "coopmanip/serialization.hpp"
#include "coopmanip/control/law_list.hpp"
#include "coopmanip/loop.hpp"
#include "coopmanip/agent_bundle.hpp"
