// Subcommand registry of the ofsfuse CLI. Each apps/cmd_*.cc adds its subcommand at static
// initialisation time:
//   static const bool registered = ofsfuse::RegisterCommand(&SetupSimulate);
// where SetupSimulate(CLI::App& app) creates app.add_subcommand(...) and sets its callback.
// A callback throws ofsfuse::InputError for bad input (exit 2), anything else for failures (1).
#pragma once

#include <CLI/CLI.hpp>

namespace ofsfuse {

using CommandSetup = void (*)(CLI::App& app);
bool RegisterCommand(CommandSetup setup);

}  // namespace ofsfuse
