// ofsfuse: one program, one subcommand per tool (DESIGN.md, "Command line").
// Exit codes: 0 success, 2 bad input (message on stderr), 1 other failures.
#include <cmath>
#include <cstdio>
#include <exception>
#include <string>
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

namespace {
// Every floating-point flag of every subcommand refuses nan and inf (issue 17): CLI11's Range
// and NonNegativeNumber compare with < and >, which a NaN passes (`--duration nan` ran a default
// 120 s simulation with exit 0). An invisible validator (no description, so the help is
// unchanged) added to each option whose type is FLOAT; a text that is not a number is left to
// the option's own conversion error.
void RequireFiniteNumbers(CLI::App* app) {
  const CLI::Validator finite(
      [](std::string& text) -> std::string {
        double v = 0.0;
        if (CLI::detail::lexical_cast(text, v) && !std::isfinite(v)) {
          return "expected a finite number, got " + text;
        }
        return {};
      },
      "");
  for (CLI::Option* o : app->get_options()) {
    if (o->get_type_name().rfind("FLOAT", 0) == 0) o->check(finite);
  }
  for (CLI::App* sub : app->get_subcommands([](CLI::App*) { return true; })) {
    RequireFiniteNumbers(sub);
  }
}
}  // namespace
}  // namespace ofsfuse

int main(int argc, char** argv) {
  CLI::App app{"ofsfuse: optical-flow + camera pose estimation for the air-bearing testbed"};
  app.require_subcommand(1);
  app.set_version_flag("--version", OFSFUSE_VERSION);
  for (ofsfuse::CommandSetup setup : ofsfuse::Registry()) setup(app);
  ofsfuse::RequireFiniteNumbers(&app);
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
