# taplab_bench: the side-by-side benchmark against LAMMPS (see README.md).
#
# Two ways in:
#  - from the top-level build, once its CMakeLists.txt has `add_subdirectory(bench)`;
#  - on its own, `cmake -S bench -B BUILD_DIR`: the repository is then pulled in as a
#    subproject (tests off, EXCLUDE_FROM_ALL) and only the libraries the bench programs link are
#    built (the scripts build one program each: `--target taplab_bench` needs only the engine).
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

# taplab_bench_voronoi: taplab's CGAL Voronoi volumes against voro++ (README.md). voro++ (Debian
# voro++-dev) is a dependency of this benchmark only: without it the target is skipped and
# nothing else changes.
find_path(VOROPP_INCLUDE_DIR voro++/voro++.hh)
find_library(VOROPP_LIBRARY NAMES voro++)
if(VOROPP_INCLUDE_DIR AND VOROPP_LIBRARY)
  add_executable(taplab_bench_voronoi bench_voronoi.cpp)
  target_compile_features(taplab_bench_voronoi PRIVATE cxx_std_20)
  target_compile_options(taplab_bench_voronoi PRIVATE -Wall -Wextra)
  target_include_directories(taplab_bench_voronoi SYSTEM PRIVATE ${VOROPP_INCLUDE_DIR})
  target_link_libraries(taplab_bench_voronoi PRIVATE taplab_observables ${VOROPP_LIBRARY})
else()
  message(STATUS "bench: voro++ not found (Debian: voro++-dev), taplab_bench_voronoi is skipped")
endif()

# taplab_bench_store: the cost of storing a tap against the tap (README.md); the real store and
# the service's observables.
add_executable(taplab_bench_store bench_store.cpp)
target_compile_features(taplab_bench_store PRIVATE cxx_std_20)
target_compile_options(taplab_bench_store PRIVATE -Wall -Wextra)
target_link_libraries(taplab_bench_store PRIVATE taplab_server)

# taplab_bench_memory: the engine's memory per grain (README.md). Its own program: it replaces
# the global operator new and delete to count the bytes allocated.
add_executable(taplab_bench_memory bench_memory.cpp)
target_compile_features(taplab_bench_memory PRIVATE cxx_std_20)
target_compile_options(taplab_bench_memory PRIVATE -Wall -Wextra)
target_link_libraries(taplab_bench_memory PRIVATE taplab_engine)

# taplab_accuracy: what each numerical knob costs and buys (docs/ACCURACY.md); the engine, and the
# service's SVG renderer for the error-against-cost plot.
add_executable(taplab_accuracy bench_accuracy.cpp)
target_compile_features(taplab_accuracy PRIVATE cxx_std_20)
target_compile_options(taplab_accuracy PRIVATE -Wall -Wextra)
target_link_libraries(taplab_accuracy PRIVATE taplab_server)

# taplab_settling: where a tap's steps go, per rest criterion, on the same prepared beds
# (docs/ACCURACY.md, "Settling"); the engine alone.
add_executable(taplab_settling bench_settling.cpp)
target_compile_features(taplab_settling PRIVATE cxx_std_20)
target_compile_options(taplab_settling PRIVATE -Wall -Wextra)
target_link_libraries(taplab_settling PRIVATE taplab_engine)

# The pack each preparation builds and its cost (dry pour against sediment).
add_executable(taplab_preparation bench_preparation.cpp)
target_compile_features(taplab_preparation PRIVATE cxx_std_20)
target_compile_options(taplab_preparation PRIVATE -Wall -Wextra)
target_link_libraries(taplab_preparation PRIVATE taplab_engine)

# taplab_bench_queue: the task queue's cost per claimed task on any store (SQLite file or
# PostgreSQL URL), without the engine (bench/run_shared_queue.sh).
add_executable(taplab_bench_queue bench_queue.cpp)
target_compile_features(taplab_bench_queue PRIVATE cxx_std_20)
target_compile_options(taplab_bench_queue PRIVATE -Wall -Wextra)
target_link_libraries(taplab_bench_queue PRIVATE taplab_store)
target_include_directories(taplab_bench_queue PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/..)

# taplab_bench_events: how late the live progress reports a tap another process's worker wrote
# (bench/run_shared_queue.sh).
if(NOT TARGET PkgConfig::HTTPLIB)  # imported in the top-level directory's scope only
  find_package(PkgConfig REQUIRED)
  pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
endif()
if(NOT TARGET nlohmann_json::nlohmann_json)
  find_package(nlohmann_json 3.11 REQUIRED CONFIG)
endif()
add_executable(taplab_bench_events bench_events.cpp)
target_compile_features(taplab_bench_events PRIVATE cxx_std_20)
target_compile_options(taplab_bench_events PRIVATE -Wall -Wextra)
target_link_libraries(taplab_bench_events PRIVATE taplab_store PkgConfig::HTTPLIB nlohmann_json::nlohmann_json)
target_include_directories(taplab_bench_events PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/..)
