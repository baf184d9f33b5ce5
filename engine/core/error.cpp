#include "engine/core/error.h"

namespace strehl {

void throw_call_error(const char* library, int code, const char* detail, const char* call, const char* file,
                      int line) {
  fail(library, " error ", code, " (", detail, ") in ", call, " at ", file, ":", line);
}

}  // namespace strehl
