// Error types with user-facing context.
#include "common/error.h"

namespace d3flow {

IoError::IoError(const std::string& path, const std::string& reason)
    : std::runtime_error(path + ": " + reason), path_(path) {}

std::string OptionError(const std::string& owner, const std::string& field, const std::string& value,
                        const std::string& constraint) {
  return "Invalid configuration. " + owner + "::" + field + " = " + value + ". Violated constraint: " + constraint;
}

}  // namespace d3flow
