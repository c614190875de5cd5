# libFuzzer targets (clang, ASan + UBSan) for the input handling: the scene and sweep parsers, the
# packing readers, the checkpoint decoder and the HTTP routes. Only with -DTAPLAB_FUZZ=ON;
# scripts/fuzz.sh configures, builds and runs them. Seeds: fuzz/corpus/<target>/; inputs that
# once failed: fuzz/regressions/<target>/ (replayed by tests/api and tests/engine).
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "TAPLAB_FUZZ needs clang (libFuzzer): configure with CXX=clang++")
endif()

# A sanitizer report is a finding: stop at the first one instead of printing and going on.
set(TAPLAB_FUZZ_SANITIZERS address,undefined)
set(TAPLAB_FUZZ_COMPILE -fsanitize=fuzzer-no-link,${TAPLAB_FUZZ_SANITIZERS}
    -fno-sanitize-recover=undefined -fno-omit-frame-pointer -g)

# The libraries a target links are instrumented for coverage and sanitized; whatever links them
# links the sanitizer runtimes too.
function(taplab_fuzz_instrument)
  foreach(lib IN LISTS ARGN)
    get_target_property(done ${lib} TAPLAB_FUZZ_INSTRUMENTED)
    if(NOT done)
      target_compile_options(${lib} PRIVATE ${TAPLAB_FUZZ_COMPILE})
      target_link_options(${lib} INTERFACE -fsanitize=${TAPLAB_FUZZ_SANITIZERS})
      set_target_properties(${lib} PROPERTIES TAPLAB_FUZZ_INSTRUMENTED ON)
    endif()
  endforeach()
endfunction()

# One fuzz target per source file: fuzz_<name> from fuzz/fuzz_<name>.cpp.
function(taplab_fuzz_target name)
  cmake_parse_arguments(F "" "" "LIBS" ${ARGN})
  taplab_fuzz_instrument(${F_LIBS})
  add_executable(fuzz_${name} fuzz_${name}.cpp)
  target_compile_options(fuzz_${name} PRIVATE ${TAPLAB_FUZZ_COMPILE})
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer,${TAPLAB_FUZZ_SANITIZERS})
  target_link_libraries(fuzz_${name} PRIVATE ${F_LIBS})
endfunction()

taplab_fuzz_target(scene LIBS taplab_api)
taplab_fuzz_target(packing LIBS taplab_api)
taplab_fuzz_target(checkpoint LIBS taplab_engine)
# server/cli/analyze.cpp captures a structured binding in a lambda (C++20, P1091), which clang 14
# does not compile; nothing the HTTP target drives calls `taplab analyze` (only server/cli/main.cpp
# does), so the fuzz build's server library leaves it out. The taplab executable is not built here.
get_target_property(taplab_server_sources taplab_server SOURCES)
list(REMOVE_ITEM taplab_server_sources server/cli/analyze.cpp)
set_target_properties(taplab_server PROPERTIES SOURCES "${taplab_server_sources}")
set_target_properties(taplab PROPERTIES EXCLUDE_FROM_ALL ON)
taplab_fuzz_target(http LIBS taplab_server taplab_api taplab_store taplab_observables taplab_engine)

# Writes the checkpoint seeds (fuzz/corpus/checkpoint/) from real engine runs; built on request.
add_executable(fuzz_seed_checkpoint EXCLUDE_FROM_ALL seed_checkpoint.cpp)
target_link_libraries(fuzz_seed_checkpoint PRIVATE taplab_api taplab_engine)
