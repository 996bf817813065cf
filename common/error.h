// Error types that carry the user-facing context (file, field, value) of bad input or configuration.
#pragma once

#include <stdexcept>
#include <string>

namespace d3flow {

// Thrown for bad user input or configuration. The message names the file/field and the violated constraint;
// the CLI turns it into exit code 2, the server into INVALID_ARGUMENT.
class InvalidArgument : public std::runtime_error {
 public:
  explicit InvalidArgument(const std::string& what) : std::runtime_error(what) {}
};

// Thrown when a file cannot be read or written (missing, corrupt, unwritable). Exit code 3 in the CLI.
class IoError : public std::runtime_error {
 public:
  IoError(const std::string& path, const std::string& reason);
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

// Ceres-style option check: "Invalid configuration. <struct>::<field> = <value>. Violated constraint: <c>".
std::string OptionError(const std::string& owner, const std::string& field, const std::string& value,
                        const std::string& constraint);

}  // namespace d3flow

// Throws d3flow::InvalidArgument naming the option and constraint when `cond` is false.
#define D3FLOW_CHECK_OPTION(cond, owner, field, value)                                                  \
  do {                                                                                                   \
    if (!(cond)) throw ::d3flow::InvalidArgument(::d3flow::OptionError(owner, field, value, #cond));     \
  } while (0)
