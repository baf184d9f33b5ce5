// strehl: the command line. The only place that reads argv or the environment.
#include <iostream>

#include "apps/cli_common.h"
#include "apps/version.h"
#include "engine/core/error.h"

int main(int argc, char** argv) {
  CLI::App app{"strehl: a CUDA-first extreme-AO loop simulator (pyramid WFS, 40x40 DM, U-Net and SAC control)"};
  app.require_subcommand(1);
  app.set_help_all_flag("--help-all", "help for every subcommand");
  app.set_version_flag("--version", strehl::cli::strehl_version(), "the commit and build flags of this binary");
  strehl::cli::register_run(app);
  strehl::cli::register_screens(app);
  strehl::cli::register_wfs(app);
  strehl::cli::register_psf(app);
  strehl::cli::register_calibrate(app);
  strehl::cli::register_scan_gain(app);
  strehl::cli::register_dataset(app);
  strehl::cli::register_train_unet(app);
  strehl::cli::register_eval_reconstruction(app);
  strehl::cli::register_train_rl(app);
  strehl::cli::register_predictive_check(app);
  strehl::cli::register_bench(app);
  strehl::cli::register_reproduce(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const strehl::Error& e) {
    std::cerr << "strehl: error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "strehl: error: " << e.what() << "\n";
    return 3;
  }
  return 0;
}
