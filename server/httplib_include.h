// cpp-httplib, for every file of ours that needs it. Its <resolv.h> defines a `_res` macro that
// breaks Eigen's headers included after it (a parameter of Eigen's products is named _res), and
// clang-format's include sorting cannot keep Eigen first by hand; nothing of ours uses the
// resolver's state, so the macro goes.
#pragma once

#include <httplib.h>

#undef _res
