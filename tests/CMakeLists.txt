find_package(GTest REQUIRED CONFIG)
include(GoogleTest)

# One executable per layer; every test file in the layer's folder joins it.
function(taplab_test_suite name folder)
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${folder}/*.cpp)
  if(sources)
    add_executable(${name} ${sources})
    target_link_libraries(${name} PRIVATE ${ARGN} GTest::gtest GTest::gtest_main)
    target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
  endif()
endfunction()

taplab_test_suite(test_engine engine taplab_engine)
taplab_test_suite(test_observables observables taplab_observables)
taplab_test_suite(test_api api taplab_api)
taplab_test_suite(test_store store taplab_store)
taplab_test_suite(test_server server taplab_server)
if(TARGET test_server)
  # The crash test starts the real daemon as a separate process.
  target_compile_definitions(test_server PRIVATE TAPLAB_BINARY="$<TARGET_FILE:taplab>")
  add_dependencies(test_server taplab)
endif()
