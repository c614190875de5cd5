// What the fuzz targets share: an unexpected outcome is a finding, reported on stderr and ended
// with abort() so that libFuzzer keeps the input (crash-*) and prints the stack.
#pragma once

#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <typeinfo>

namespace taplab::fuzz {

[[noreturn]] inline void finding(const std::string& what) {
  std::fprintf(stderr, "\n==== taplab fuzz finding: %s\n", what.c_str());
  std::fflush(stderr);
  std::abort();
}

// An exception of a type the API does not document for this entry point.
[[noreturn]] inline void unexpected(const char* entry, const std::exception& e) {
  finding(std::string(entry) + " threw an undocumented " + typeid(e).name() + ": " + e.what());
}

}  // namespace taplab::fuzz
