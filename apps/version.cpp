#include "apps/version.h"

#include "strehl_git_version.h"  // generated at every build (cmake/git_version.cmake)

#ifndef STREHL_BUILD_DESCRIPTION
#define STREHL_BUILD_DESCRIPTION "unknown build"
#endif

namespace strehl::cli {

std::string strehl_version() { return std::string("strehl ") + STREHL_GIT_VERSION + " (" + STREHL_BUILD_DESCRIPTION + ")"; }

}  // namespace strehl::cli
