# Run at every build (cmake -P): writes OUT, a header defining STREHL_GIT_VERSION from `git describe` of SRC,
# only when it changed, so that a new commit recompiles one file and an unchanged tree nothing.
execute_process(COMMAND git -C "${SRC}" describe --always --dirty --abbrev=12
                OUTPUT_VARIABLE version ERROR_QUIET OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE status)
if(NOT status EQUAL 0 OR version STREQUAL "")
  set(version "unknown (not built from a git checkout)")
endif()
set(text "#define STREHL_GIT_VERSION \"${version}\"\n")
set(old "")
if(EXISTS "${OUT}")
  file(READ "${OUT}" old)
endif()
if(NOT old STREQUAL text)
  file(WRITE "${OUT}" "${text}")
endif()
