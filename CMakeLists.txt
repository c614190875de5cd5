cmake_minimum_required(VERSION 3.25)
project(taplab VERSION 0.1.0 LANGUAGES CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
add_compile_options(-Wall -Wextra)
# GCC 12 reports a false -Wrestrict inside std::string's operator+ at -O2 (GCC PR 105329).
add_compile_options($<$<CXX_COMPILER_ID:GNU>:-Wno-restrict>)
# Bit-identical results need IEEE arithmetic exactly as written: no -ffast-math, no FMA
# contraction that would differ between builds.
add_compile_options(-ffp-contract=off)

option(TAPLAB_BUILD_TESTS "Build the GoogleTest suite" ON)
option(TAPLAB_FUZZ "Build the libFuzzer targets in fuzz/ (clang; scripts/fuzz.sh)" OFF)
# Sanitizers for every target (scripts/sanitize.sh): "address,undefined" or "thread"; empty: none.
set(TAPLAB_SANITIZE "" CACHE STRING "Sanitizers for every target: address,undefined | thread | empty")
if(TAPLAB_SANITIZE)
  add_compile_options(-fsanitize=${TAPLAB_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=${TAPLAB_SANITIZE})
endif()

find_package(Threads REQUIRED)
find_package(nlohmann_json 3.11 REQUIRED CONFIG)
find_package(SQLite3 REQUIRED)
find_package(PkgConfig REQUIRED)
# Debian's cpp-httplib is a compiled library; its pkg-config flags must match the build of the .so.
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
pkg_check_modules(PQXX REQUIRED IMPORTED_TARGET libpqxx)

# engine/: the DEM engine, no JSON, HTTP or SQL.
add_library(taplab_engine
  engine/scene.cpp
  engine/geometry.cpp
  engine/random.cpp
  engine/effects.cpp
  engine/neighbors.cpp
  engine/simulation.cpp
  engine/contact_kernel.cpp
  engine/thread_team.cpp
  engine/protocol.cpp
  engine/checkpoint.cpp
  engine/xyz.cpp
)
target_include_directories(taplab_engine PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
# The contact kernel is evaluated in vector registers: sqrt without errno and selects instead of
# branches need these two; neither changes a computed value (IEEE operations, round to nearest).
set_source_files_properties(engine/contact_kernel.cpp PROPERTIES
  COMPILE_OPTIONS "$<$<CXX_COMPILER_ID:GNU,Clang>:-fno-math-errno;-fno-trapping-math>")
target_link_libraries(taplab_engine PUBLIC Threads::Threads)

# observables/: the analysis behind the paper's figures (PHYSICS.md §5), pure functions on resting
# states; Eigen for the fits, CGAL for the Voronoi tessellation (one translation unit).
find_package(Eigen3 3.4 REQUIRED CONFIG)
find_package(CGAL 5.5 REQUIRED CONFIG)
add_library(taplab_observables
  observables/histogram.cpp
  observables/voronoi.cpp
  observables/voronoi_stats.cpp
  observables/radial_distribution.cpp
  observables/contacts.cpp
  observables/displacements.cpp
  observables/heterogeneity.cpp
  observables/diffusion.cpp
  observables/compaction_fit.cpp
)
target_include_directories(taplab_observables PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
# The headers expose neither Eigen nor CGAL, so users of the library do not compile with them.
target_link_libraries(taplab_observables PUBLIC taplab_engine PRIVATE Eigen3::Eigen CGAL::CGAL)

# api/: the wire formats: JSON scenes (validation with JSON pointers) and, in api/formats/, the
# packing files of other codes (XYZ, extended XYZ, CSV, LAMMPS dump and data).
add_library(taplab_api
  api/scene_json.cpp
  api/sweep.cpp
  api/formats/packing.cpp
  api/formats/text.cpp
  api/formats/xyz.cpp
  api/formats/csv.cpp
  api/formats/lammps.cpp
  api/formats/positions.cpp
)
target_include_directories(taplab_api PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(taplab_api PUBLIC taplab_engine nlohmann_json::nlohmann_json)
target_compile_definitions(taplab_api PRIVATE
  TAPLAB_SCENE_SCHEMA_PATH="${CMAKE_CURRENT_SOURCE_DIR}/api/scene.schema.json")

# store/: persistence behind two interfaces (store/job_store.hpp, store/task_queue.hpp); the
# SQLite backend in store/sqlite/ is the only code that includes sqlite3.h, the PostgreSQL one in
# store/postgres/ the only code that includes libpqxx.
add_library(taplab_store
  store/checks.cpp
  store/codec.cpp
  store/open.cpp
  store/sqlite/database.cpp
  store/sqlite/job_store.cpp
  store/sqlite/migrations.cpp
  store/sqlite/rows.cpp
  store/sqlite/sqlite_store.cpp
  store/sqlite/task_queue.cpp
  store/sqlite/sweeps.cpp
  store/postgres/convert.cpp
  store/postgres/job_store.cpp
  store/postgres/migrations.cpp
  store/postgres/pg_store.cpp
  store/postgres/task_queue.cpp
)
target_include_directories(taplab_store PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(taplab_store PUBLIC taplab_engine PRIVATE SQLite::SQLite3 PkgConfig::PQXX)

# server/: the process, one folder per concern: http/ (the daemon), jobs/ (running taps),
# figures/ (plots), cli/ (the command line).
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/api/openapi.yaml TAPLAB_OPENAPI_TEXT)
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/api/scene.schema.json TAPLAB_SCHEMA_TEXT)
configure_file(server/http/embedded.hpp.in ${CMAKE_CURRENT_BINARY_DIR}/generated/server/http/embedded.hpp @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS
  ${CMAKE_CURRENT_SOURCE_DIR}/api/openapi.yaml ${CMAKE_CURRENT_SOURCE_DIR}/api/scene.schema.json)

add_library(taplab_server
  server/log.cpp
  # http/: the daemon's routes and metrics
  server/http/service.cpp
  server/http/routes_jobs.cpp
  server/http/routes_results.cpp
  server/http/routes_service.cpp
  server/http/routes_sweeps.cpp
  server/http/support.cpp
  server/http/metrics.cpp
  server/http/auth.cpp
  # jobs/: the worker pool, the tap runner shared with `taplab run`, observation, the cost model
  server/jobs/worker_pool.cpp
  server/jobs/worker_command.cpp
  server/jobs/run_job.cpp
  server/jobs/tap_runner.cpp
  server/jobs/observe.cpp
  server/jobs/cost.cpp
  server/jobs/stored_pack.cpp
  # figures/: SVG plots, the results pages, the comparison of jobs
  server/figures/svg.cpp
  server/figures/results.cpp
  server/figures/compare.cpp
  server/figures/sweep.cpp
  # cli/: the client commands and `taplab analyze`
  server/cli/client.cpp
  server/cli/analyze.cpp
)
target_include_directories(taplab_server PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}
  PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
# The version `taplab --version`, GET /v1/health and taplab_build_info report.
target_compile_definitions(taplab_server PUBLIC TAPLAB_VERSION="${PROJECT_VERSION}")
target_link_libraries(taplab_server PUBLIC taplab_engine taplab_api taplab_store taplab_observables
  PkgConfig::HTTPLIB)

add_executable(taplab server/cli/main.cpp)
target_link_libraries(taplab PRIVATE taplab_server)

if(TAPLAB_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

option(TAPLAB_BUILD_BENCH "Build the benchmark programs in bench/" ON)
if(TAPLAB_BUILD_BENCH)
  add_subdirectory(bench)
endif()

if(TAPLAB_FUZZ)
  add_subdirectory(fuzz)
endif()
