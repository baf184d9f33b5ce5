// Typed YAML configs: the built-in default is the paper file, base files merge, --set overrides
// reach nested and list fields, and the resolved YAML round-trips.
#include "engine/config/config_io.h"
#include "engine/core/error.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

std::string configs() { return std::string(STREHL_SOURCE_DIR) + "/configs/"; }

TEST(Config, BuiltInDefaultIsThePaperFileM9R12) {
  SystemConfig builtin = load_config("");
  SystemConfig file = load_config(configs() + "paper/m9_r12.yaml");
  file.name = builtin.name;
  EXPECT_EQ(config_to_yaml(builtin), config_to_yaml(file));
}

TEST(Config, SixPaperCasesDifferOnlyInMagnitudeR0AndTheAuthorsGainsAndPenalty) {
  for (int m : {0, 9})
    for (int r : {8, 12, 16}) {
      SystemConfig c = load_config(configs() + "paper/m" + std::to_string(m) + "_r" + std::to_string(r) + ".yaml");
      EXPECT_EQ(c.wfs.magnitude, m);
      EXPECT_NEAR(c.atmosphere.r0_m, r / 100.0, 1e-12);
      // SPEC.md section 2: 0.99 everywhere at M = 0; 0.99 / 0.9 / 0.7 at M = 9.
      const double gain = m == 0 || r == 8 ? 0.99 : (r == 12 ? 0.9 : 0.7);
      EXPECT_EQ(c.control.gain_hddm, gain);
      EXPECT_EQ(c.control.gain_tt, gain);
      SystemConfig base = load_config(configs() + "paper/base.yaml");
      c.wfs.magnitude = base.wfs.magnitude;
      c.atmosphere.r0_m = base.atmosphere.r0_m;
      c.control.gain_hddm = base.control.gain_hddm;
      c.control.gain_tt = base.control.gain_tt;
      // The paper's neighbour-penalty weight: 1e-4 at M = 0, 1e-5 (the base) at M = 9.
      EXPECT_EQ(c.sac.penalty_weight, m == 0 ? 1e-4 : 1e-5);
      c.sac.penalty_weight = base.sac.penalty_weight;
      c.name = base.name;
      EXPECT_EQ(config_to_yaml(c), config_to_yaml(base));
    }
}

TEST(Config, SmallInheritsFromPaperBase) {
  SystemConfig c = load_config(configs() + "small.yaml");
  EXPECT_EQ(c.pupil.pixels, 64);
  EXPECT_EQ(c.dm.actuators, 8);
  EXPECT_EQ(c.atmosphere.layers.size(), 3u);
  EXPECT_DOUBLE_EQ(c.wfs.wavelength_um, 0.85);  // from the base
}

TEST(Config, SetOverridesNestedAndListFields) {
  SystemConfig c = load_config(configs() + "small.yaml",
                               {"atmosphere.r0_m=0.16", "atmosphere.layers.2.wind_speed_mps=40", "wfs.apex=corner",
                                "loop.envs=4", "wfs.photon_noise=false"});
  EXPECT_DOUBLE_EQ(c.atmosphere.r0_m, 0.16);
  EXPECT_DOUBLE_EQ(c.atmosphere.layers[2].wind_speed_mps, 40);
  EXPECT_DOUBLE_EQ(c.atmosphere.layers[0].wind_speed_mps, 15);
  EXPECT_EQ(c.wfs.apex, "corner");
  EXPECT_EQ(c.loop.envs, 4);
  EXPECT_FALSE(c.wfs.photon_noise);
  EXPECT_EQ(c.pupil.pixels, 64);  // the file's values survive the overrides
  EXPECT_THROW(load_config("", {"atmosphere.layers.7.fraction=1"}), Error);
  EXPECT_THROW(load_config("", {"loop.envs=2.5"}), Error);
  EXPECT_THROW(load_config("", {"wfs.bogus=1"}), Error);
}

// sac.change (experiment 7): defaults, a list of numbers as YAML or as "30,30,40", and every bad
// value refused with the key and what is allowed.
TEST(Config, SacChangeParsesListsAndRefusesBadValues) {
  const SystemConfig d = load_config("");
  EXPECT_EQ(d.sac.change.frame, 0);
  EXPECT_EQ(d.sac.change.kind, "none");
  EXPECT_FALSE(d.sac.change.active());
  EXPECT_EQ(d.sac.change.wind_speeds_mps, (std::vector<double>{30, 30, 40}));
  const SystemConfig c = load_config(configs() + "small.yaml", {"sac.change.frame=40", "sac.change.kind=wind_speed",
                                                                "sac.change.wind_speeds_mps=[20, 25.5, 40]"});
  EXPECT_EQ(c.sac.change.frame, 40);
  EXPECT_EQ(c.sac.change.wind_speeds_mps, (std::vector<double>{20, 25.5, 40}));
  const SystemConfig comma = load_config("", {"sac.change.wind_speeds_mps=1,2.5, 3"});
  EXPECT_EQ(comma.sac.change.wind_speeds_mps, (std::vector<double>{1, 2.5, 3}));
  // The resolved YAML keeps the list.
  const std::string path = ::testing::TempDir() + "/strehl_change.yaml";
  save_config(c, path);
  EXPECT_EQ(load_config(path).sac.change.wind_speeds_mps, c.sac.change.wind_speeds_mps);
  // One stream for all agents: the updates cannot overlap there, and overlap_updates (on by default) has no effect.
  const SystemConfig one_stream = load_config("", {"sac.agent_streams=false"});
  EXPECT_FALSE(one_stream.sac.agent_streams);
  EXPECT_TRUE(one_stream.sac.overlap_updates);

  auto refused = [](const std::vector<std::string>& overrides, const std::string& needle) {
    try {
      load_config("", overrides);
    } catch (const Error& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find(needle), std::string::npos) << what;
      return;
    }
    ADD_FAILURE() << overrides.front() << " was accepted";
  };
  refused({"sac.change.kind=sideways"}, "sac.change.kind = 'sideways' is not allowed; choose one of: none, wind_direction");
  refused({"sac.change.frame=-1"}, "sac.change.frame = -1 must be in");
  refused({"sac.change.frame=40"}, "sac.change.frame = 40 needs sac.change.kind");
  refused({"sac.change.kind=r0"}, "sac.change.kind = 'r0' needs sac.change.frame >= 1");
  refused({"sac.change.frame=40", "sac.change.kind=wind_speed", "sac.change.wind_speeds_mps=30,40"},
          "sac.change.wind_speeds_mps has 2 value(s) for 3 atmosphere.layers");
  refused({"sac.change.wind_speeds_mps=30,fast,40"}, "sac.change.wind_speeds_mps = '30,fast,40' is not a list of numbers");
  refused({"sac.change.wind_speeds_mps=30,,40"}, "sac.change.wind_speeds_mps");
  refused({"sac.change.wind_speeds_mps=[30, -1, 40]"}, "sac.change.wind_speeds_mps.1 = -1 must be >= 0");
  refused({"sac.change.r0_m=0"}, "sac.change.r0_m = 0 must be > 0");
  refused({"sac.change.wind_direction_offset_deg=400"}, "sac.change.wind_direction_offset_deg = 400 must be in");
  refused({"sac.change.scratch=maybe"}, "sac.change.scratch = 'maybe' is not a boolean");
  refused({"sac.change.explore_always=2"}, "sac.change.explore_always");
  refused({"sac.change.reset_optimizers=true"}, "unknown key 'sac.change.reset_optimizers'");
}

TEST(Config, ResolvedYamlRoundTrips) {
  SystemConfig c = load_config(configs() + "small.yaml", {"atmosphere.L0_m=25.5"});
  std::string yaml = config_to_yaml(c);
  std::string path = ::testing::TempDir() + "/strehl_roundtrip.yaml";
  save_config(c, path);
  EXPECT_EQ(config_to_yaml(load_config(path)), yaml);
}

}  // namespace
}  // namespace strehl
