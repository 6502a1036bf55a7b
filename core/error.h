// Errors that every library may raise. InputError is bad input from the user (a malformed file,
// an inconsistent flag): the CLI prints its message and exits with code 2.
#pragma once

#include <stdexcept>
#include <string>

namespace ofsfuse {

class InputError : public std::runtime_error {
 public:
  explicit InputError(const std::string& what) : std::runtime_error(what) {}
};

}  // namespace ofsfuse
