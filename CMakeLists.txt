cmake_minimum_required(VERSION 3.25)
project(ekfslam VERSION 0.1.0 LANGUAGES CXX)

# Release by default: the filter's cost figures only mean something optimised.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(EKFSLAM_WERROR "Treat warnings as errors (CI turns this on)" OFF)
option(EKFSLAM_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(EKFSLAM_BUILD_TESTS "Build the GoogleTest suites" ON)
option(EKFSLAM_BUILD_BENCH "Build the Google Benchmark suites" ON)
option(EKFSLAM_BUILD_MRPT_COMPARISON "Build the side-by-side comparison with MRPT (needs libmrpt-dev)" ON)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(fmt REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
# The vision front ends (src/ekfslam/vision) call OpenCV for what it already does well.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d video)

add_library(ekfslam_warnings INTERFACE)
target_compile_options(ekfslam_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow
  -Wnon-virtual-dtor -Wold-style-cast -Wcast-align -Woverloaded-virtual -Wconversion
  -Wno-sign-conversion -Wdouble-promotion -Wformat=2 -Wimplicit-fallthrough)
if(EKFSLAM_WERROR)
  target_compile_options(ekfslam_warnings INTERFACE -Werror)
endif()
if(EKFSLAM_SANITIZE)
  # GCC 12's flow analysis reports false maybe-uninitialized warnings inside libstdc++
  # (std::regex, std::function) once the sanitizers instrument the code; the Release
  # build keeps the warning, so real cases are still caught there.
  target_compile_options(ekfslam_warnings INTERFACE -fsanitize=address,undefined
    -fno-sanitize-recover=undefined -fno-omit-frame-pointer -Wno-maybe-uninitialized)
  target_link_options(ekfslam_warnings INTERFACE -fsanitize=address,undefined)
endif()

# Where tests and benchmarks find ../shared/datasets; EKFSLAM_DATASETS in the
# environment overrides it at run time.
set(EKFSLAM_DATASETS_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../shared/datasets" CACHE PATH
  "Folder with the shared real data sets")

# One library: every module under src/ekfslam/<module>/, tests kept beside
# each module in <module>/tests/.
file(GLOB_RECURSE EKFSLAM_LIBRARY_SOURCES CONFIGURE_DEPENDS src/ekfslam/*.cpp)
list(FILTER EKFSLAM_LIBRARY_SOURCES EXCLUDE REGEX "/tests/")
add_library(ekfslam STATIC ${EKFSLAM_LIBRARY_SOURCES})
target_include_directories(ekfslam PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(ekfslam PUBLIC Eigen3::Eigen fmt::fmt nlohmann_json::nlohmann_json
  ${OpenCV_LIBS} PRIVATE ekfslam_warnings)
target_compile_definitions(ekfslam PUBLIC EKFSLAM_DATASETS_DIR="${EKFSLAM_DATASETS_DIR}")

add_executable(ekfslam_cli apps/ekfslam/main.cpp)
file(GLOB EKFSLAM_APP_SOURCES CONFIGURE_DEPENDS apps/ekfslam/*.cpp)
target_sources(ekfslam_cli PRIVATE ${EKFSLAM_APP_SOURCES})
set_target_properties(ekfslam_cli PROPERTIES OUTPUT_NAME ekfslam)
target_link_libraries(ekfslam_cli PRIVATE ekfslam CLI11::CLI11 ekfslam_warnings)

if(EKFSLAM_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  # One test binary per folder of tests: src/ekfslam/core/tests -> test_core,
  # src/ekfslam/pipelines/range_bearing/tests -> test_pipelines_range_bearing.
  file(GLOB_RECURSE EKFSLAM_TEST_SOURCES CONFIGURE_DEPENDS src/ekfslam/*.cpp)
  list(FILTER EKFSLAM_TEST_SOURCES INCLUDE REGEX "/tests/[^/]+\\.cpp$")
  set(EKFSLAM_TEST_DIRS "")
  foreach(test_source ${EKFSLAM_TEST_SOURCES})
    get_filename_component(test_dir ${test_source} DIRECTORY)
    list(APPEND EKFSLAM_TEST_DIRS ${test_dir})
  endforeach()
  list(REMOVE_DUPLICATES EKFSLAM_TEST_DIRS)
  # Tests sharing a once-computed fixture (a static or SetUpTestSuite run over a data set)
  # run as one ctest test, one process: gtest_discover_tests starts a process per test,
  # which would recompute the fixture for each. Entries: module|ctest name|gtest filter
  # [|label]. Label "heavy": left out of the sanitizer pass of scripts/test.sh, which runs
  # the "sanitizer_subset" entries instead (each heavy code path once); Release runs all
  # but the subsets. (MrclamLeaveOneOut's calibration also runs in MrclamShippedRun.)
  set(EKFSLAM_SHARED_FIXTURE_TESTS
    "pipelines_mrclam|MrclamShippedRun|MrclamSlam.*:MrclamCalibration.FittedModelIsPhysical"
    "pipelines_mrclam|MrclamLeaveOneOut|MrclamCalibration.LeaveOneOut*|heavy"
    "pipelines_mrclam|MrclamMultiHypothesis|MrclamMultiHypothesis.JointLikelihood*:MrclamMultiHypothesis.Refinement*:MrclamMultiHypothesis.Abstention*|heavy"
    # Robot 5's two refined runs take as long as the rest of the group: apart, ctest -j2 runs them beside it.
    "pipelines_mrclam|MrclamMultiHypothesisRobot5|MrclamMultiHypothesis.UnknownAssociationOnRobot5|heavy"
    "pipelines_mrclam|MrclamMultiHypothesisSubset|MrclamMultiHypothesis.SmallBeamOnRobot5|sanitizer_subset"
    "pipelines_swing|SwingSampleRun|SwingSampleRun.*"
    "pipelines_range_bearing|Sim2dUnknownSparseWorld|Sim2dUnknown.SparseNoisy*:Sim2dUnknown.SequentialUpdates*|heavy"
    "pipelines_range_bearing|Sim2dUnknownSparseWorldSubset|Sim2dUnknown.SequentialUpdates*|sanitizer_subset")
  foreach(test_dir ${EKFSLAM_TEST_DIRS})
    get_filename_component(module_dir ${test_dir} DIRECTORY)
    file(RELATIVE_PATH module_path ${CMAKE_CURRENT_SOURCE_DIR}/src/ekfslam ${module_dir})
    string(REPLACE "/" "_" module ${module_path})
    file(GLOB module_tests CONFIGURE_DEPENDS ${test_dir}/*.cpp)
    add_executable(test_${module} ${module_tests})
    target_link_libraries(test_${module} PRIVATE ekfslam GTest::gtest GTest::gtest_main
      ekfslam_warnings)
    set(shared_filters "")
    foreach(group ${EKFSLAM_SHARED_FIXTURE_TESTS})
      string(REPLACE "|" ";" fields "${group}")
      list(GET fields 0 group_module)
      if(group_module STREQUAL module)
        list(GET fields 1 group_name)
        list(GET fields 2 group_filter)
        add_test(NAME ${group_name} COMMAND test_${module} --gtest_filter=${group_filter})
        set_tests_properties(${group_name} PROPERTIES FAIL_REGULAR_EXPRESSION "Running 0 tests"
          ENVIRONMENT "EKFSLAM_BINARY=$<TARGET_FILE:ekfslam_cli>")
        list(LENGTH fields field_count)
        if(field_count GREATER 3)
          list(GET fields 3 group_label)
          set_tests_properties(${group_name} PROPERTIES LABELS ${group_label})
        endif()
        list(APPEND shared_filters ${group_filter})
      endif()
    endforeach()
    set(discover_filter "")
    if(shared_filters)
      list(JOIN shared_filters ":" excluded)
      set(discover_filter TEST_FILTER "-${excluded}")
    endif()
    gtest_discover_tests(test_${module} DISCOVERY_TIMEOUT 60 ${discover_filter}
      PROPERTIES ENVIRONMENT "EKFSLAM_BINARY=$<TARGET_FILE:ekfslam_cli>")
  endforeach()
endif()

if(EKFSLAM_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  file(GLOB EKFSLAM_BENCH_SOURCES CONFIGURE_DEPENDS bench/bench_*.cpp)
  foreach(bench_source ${EKFSLAM_BENCH_SOURCES})
    get_filename_component(bench_name ${bench_source} NAME_WE)
    add_executable(${bench_name} ${bench_source})
    target_link_libraries(${bench_name} PRIVATE ekfslam benchmark::benchmark ekfslam_warnings)
  endforeach()
endif()

# Side-by-side runs against MRPT's EKF-SLAM: a bench-only dependency, built when
# libmrpt-dev is installed (scripts/install-deps.sh --bench installs it).
if(EKFSLAM_BUILD_BENCH AND EKFSLAM_BUILD_MRPT_COMPARISON)
  find_package(mrpt-slam QUIET)
  file(GLOB EKFSLAM_MRPT_SOURCES CONFIGURE_DEPENDS bench/mrpt_comparison/*.cpp)
  if(mrpt-slam_FOUND AND EKFSLAM_MRPT_SOURCES)
    add_executable(compare_mrpt ${EKFSLAM_MRPT_SOURCES})
    target_link_libraries(compare_mrpt PRIVATE ekfslam mrpt::slam CLI11::CLI11)
    message(STATUS "MRPT ${mrpt-slam_VERSION} found: building compare_mrpt")
  elseif(NOT mrpt-slam_FOUND)
    message(STATUS "MRPT not found: compare_mrpt is not built (apt-get install libmrpt-dev)")
  endif()
endif()
