// Tests that option and IO errors name the field/file and the violated constraint.
#include <gtest/gtest.h>

#include "common/error.h"

namespace d3flow {
namespace {

TEST(Error, OptionMessageNamesFieldAndConstraint) {
  int iterations = -1;
  try {
    D3FLOW_CHECK_OPTION(iterations >= 0, "TrainOptions", "iterations", std::to_string(iterations));
    FAIL();
  } catch (const InvalidArgument& e) {
    EXPECT_STREQ(e.what(),
                 "Invalid configuration. TrainOptions::iterations = -1. Violated constraint: iterations >= 0");
  }
}

TEST(Error, IoErrorCarriesPath) {
  IoError e("/tmp/x.h5", "truncated file");
  EXPECT_EQ(e.path(), "/tmp/x.h5");
  EXPECT_STREQ(e.what(), "/tmp/x.h5: truncated file");
}

}  // namespace
}  // namespace d3flow
