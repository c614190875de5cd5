find_package(GTest REQUIRED CONFIG)
include(GoogleTest)

# The suites whose tests also run on PostgreSQL (tests/common/postgres.hpp). Under ctest they share
# one throwaway server, started by the fixture test postgres_server_start (below) before the
# first of them and stopped by postgres_server_stop after the last: ctest runs every discovered
# test as a process of its own, which must not start a server each.
set(TAPLAB_POSTGRES_SUITES test_store test_http test_jobs)
set(TAPLAB_POSTGRES_TEST_DIR ${CMAKE_BINARY_DIR}/postgres-test)

# One executable per layer; every test file in the layer's folder joins it.
function(taplab_test_suite name folder)
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${folder}/*.cpp)
  if(sources)
    add_executable(${name} ${sources})
    target_link_libraries(${name} PRIVATE ${ARGN} GTest::gtest GTest::gtest_main)
    target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
    set(properties TIMEOUT 600)
    set(options "")
    if(name IN_LIST TAPLAB_POSTGRES_SUITES)
      # Named Suite.Test/Sqlite and Suite.Test/Postgresql, without gtest's "# GetParam() = ...".
      set(options NO_PRETTY_VALUES)
      target_link_libraries(${name} PRIVATE PkgConfig::PQXX)
      # Where a test binary run by hand finds tests/postgres-server.sh for a server of its own.
      target_compile_definitions(${name} PRIVATE TAPLAB_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
      list(APPEND properties FIXTURES_REQUIRED taplab_postgres
           ENVIRONMENT TAPLAB_TEST_POSTGRES_FILE=${TAPLAB_POSTGRES_TEST_DIR}/url)
    endif()
    gtest_discover_tests(${name} ${options} DISCOVERY_TIMEOUT 60 PROPERTIES ${properties})
  endif()
endfunction()

if(NOT TARGET PkgConfig::PQXX)
  find_package(PkgConfig REQUIRED)
  pkg_check_modules(PQXX REQUIRED IMPORTED_TARGET libpqxx)
endif()
add_test(NAME postgres_server_start
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/postgres-server.sh start ${TAPLAB_POSTGRES_TEST_DIR})
add_test(NAME postgres_server_stop
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/postgres-server.sh stop ${TAPLAB_POSTGRES_TEST_DIR})
set_tests_properties(postgres_server_start PROPERTIES FIXTURES_SETUP taplab_postgres TIMEOUT 120)
set_tests_properties(postgres_server_stop PROPERTIES FIXTURES_CLEANUP taplab_postgres TIMEOUT 120)

taplab_test_suite(test_engine engine taplab_engine)
taplab_test_suite(test_observables observables taplab_observables)
taplab_test_suite(test_api api taplab_api)
taplab_test_suite(test_store store taplab_store)
taplab_test_suite(test_http http taplab_server)
taplab_test_suite(test_jobs jobs taplab_server)
taplab_test_suite(test_figures figures taplab_server)
taplab_test_suite(test_cli cli taplab_server)
foreach(suite test_http test_jobs)
  if(TARGET ${suite})
    # The crash tests start the real daemon as a separate process.
    target_compile_definitions(${suite} PRIVATE TAPLAB_BINARY="$<TARGET_FILE:taplab>")
    add_dependencies(${suite} taplab)
  endif()
endforeach()
add_subdirectory(docker)
# The Python client (clients/python, standard library only) against a real daemon with --auth.
find_program(TAPLAB_PYTHON3 python3)
if(TAPLAB_PYTHON3)
  add_test(NAME python_client
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/python/test_client.sh $<TARGET_FILE:taplab>)
  set_tests_properties(python_client PROPERTIES TIMEOUT 60)
endif()
