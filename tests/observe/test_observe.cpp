#include <gtest/gtest.h>
TEST(ObservePlaceholder, Builds) {}
