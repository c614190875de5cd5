// The InputError a reader or `taplab analyze` throws, for tests that check its line and message.
#pragma once

#include <gtest/gtest.h>

#include "api/formats/packing.hpp"

namespace taplab::test {

// The InputError that `f` throws (fails the test if it throws none).
template <class F>
api::formats::InputError input_error(F&& f) {
  try {
    f();
  } catch (const api::formats::InputError& e) {
    return e;
  }
  ADD_FAILURE() << "no InputError";
  return api::formats::InputError(-1, "none");
}

}  // namespace taplab::test
