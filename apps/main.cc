// ofsfuse: one program, one subcommand per tool (DESIGN.md, "Command line").
// Exit codes: 0 success, 2 bad input (message on stderr), 1 other failures.
#include <cstdio>
#include <exception>
#include <vector>

#include "apps/commands.h"
#include "core/error.h"

namespace ofsfuse {
namespace {
std::vector<CommandSetup>& Registry() {
  static std::vector<CommandSetup> registry;
  return registry;
}
}  // namespace

bool RegisterCommand(CommandSetup setup) {
  Registry().push_back(setup);
  return true;
}
}  // namespace ofsfuse

int main(int argc, char** argv) {
  CLI::App app{"ofsfuse: optical-flow + camera pose estimation for the air-bearing testbed"};
  app.require_subcommand(1);
  app.set_version_flag("--version", OFSFUSE_VERSION);
  for (ofsfuse::CommandSetup setup : ofsfuse::Registry()) setup(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::Success& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);
    return 2;
  } catch (const ofsfuse::InputError& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
  return 0;
}
