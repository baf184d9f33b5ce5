find_package(GTest REQUIRED)
file(GLOB STREHL_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp ${CMAKE_CURRENT_SOURCE_DIR}/*.cu)
if(NOT STREHL_HAVE_CUDA)
  foreach(f ${STREHL_TEST_SOURCES})
    if(f MATCHES "\\.cu$")
      set_source_files_properties(${f} PROPERTIES LANGUAGE CXX COMPILE_OPTIONS "-xc++")
    endif()
  endforeach()
endif()
add_executable(strehl_tests ${STREHL_TEST_SOURCES})
target_link_libraries(strehl_tests PRIVATE strehl_engine GTest::gtest GTest::gtest_main)
target_compile_definitions(strehl_tests PRIVATE STREHL_SOURCE_DIR_DEFAULT="${CMAKE_SOURCE_DIR}"
                           STREHL_BINARY_DEFAULT="$<TARGET_FILE:strehl>")
add_dependencies(strehl_tests strehl)
include(GoogleTest)
# 900 s: the small-system learning test takes about 8 minutes on 2 cores beside another test (ctest -j2), and
# hit 600 s once while the machine was busy with a build; a hang still ends well inside CI's budget.
gtest_discover_tests(strehl_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900)
