# taplab_bench: the side-by-side benchmark against LAMMPS (see README.md).
#
# Two ways in:
#  - from the top-level build, once its CMakeLists.txt has `add_subdirectory(bench)`;
#  - on its own, `cmake -S bench -B BUILD_DIR`: the repository is then pulled in as a
#    subproject (tests off) and only the engine library and this program are built.
cmake_minimum_required(VERSION 3.25)

if(NOT TARGET taplab_engine)
  if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
    set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
  endif()
  project(taplab_bench LANGUAGES CXX)
  set(TAPLAB_BUILD_TESTS OFF)
  # The repository's own build adds bench/ too; here this directory defines the program.
  set(TAPLAB_BUILD_BENCH OFF CACHE BOOL "" FORCE)
  add_subdirectory(${CMAKE_CURRENT_SOURCE_DIR}/.. taplab EXCLUDE_FROM_ALL)
endif()

# The top-level project may itself have added this directory by now.
if(TARGET taplab_bench)
  return()
endif()

add_executable(taplab_bench bench_engine.cpp)
target_compile_features(taplab_bench PRIVATE cxx_std_20)
target_compile_options(taplab_bench PRIVATE -Wall -Wextra)
target_link_libraries(taplab_bench PRIVATE taplab_engine)
