// Experiment 1's measurement (engine/evaluation/reconstruction_accuracy.h) on the small system: the
// pupil RMS against a host sum, the fixed-phase iteration converging in the linear regime, the
// pyramid's non-linearity showing at large amplitude, and the shapes shared between runs.
#include <gtest/gtest.h>

#include <cmath>

#include "engine/evaluation/reconstruction_accuracy.h"
#include "tests/test_inputs.h"

namespace strehl {
namespace {

TEST(ReconstructionAccuracy, PupilRmsRemovesPistonOverThePupilOnly) {
  auto ctx = testing::cpu_context();
  const SystemConfig c = testing::small_config();
  const int P = c.pupil.pixels, envs = 2;
  Pupil pupil(*ctx, c.telescope, P);
  std::vector<float> opd = testing::test_phase(envs, P, 3, 0.2);
  for (size_t i = 0; i < opd.size(); ++i) opd[i] += 5.f;  // a piston, and junk outside the pupil below
  opd[0] = 1e6f;
  const auto d_opd = Buffer<float>::from_host(*ctx, {envs, P, P}, opd);
  Buffer<float> scratch(*ctx, {envs * (P * P + 2)});
  const std::vector<double> rms = pupil_rms(*ctx, d_opd.data(), pupil.mask(), envs, int64_t(P) * P, pupil.valid_count(),
                                            scratch.data());
  const std::vector<float>& mask = pupil.host_mask();
  ASSERT_EQ(mask[0], 0.f);
  for (int e = 0; e < envs; ++e) {
    double sum = 0, square = 0;
    for (int i = 0; i < P * P; ++i)
      if (mask[i] > 0) sum += opd[size_t(e) * P * P + i];
    const double mean = sum / pupil.valid_count();
    for (int i = 0; i < P * P; ++i)
      if (mask[i] > 0) square += std::pow(opd[size_t(e) * P * P + i] - mean, 2);
    EXPECT_NEAR(rms[e], std::sqrt(square / pupil.valid_count()), 1e-5 * rms[e]);
  }
}

class ReconstructionAccuracySmall : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    ctx_ = testing::cpu_context().release();
    config_ = new SystemConfig(testing::small_config());
    calibration_ = new Calibration(testing::calibrate(*ctx_, *config_));
  }
  static void TearDownTestSuite() {
    delete calibration_;
    delete config_;
    delete ctx_;
  }
  static std::vector<ReconstructionTrial> measure(const ReconstructionAccuracySpec& spec) {
    return measure_reconstruction_accuracy(*ctx_, *config_, *calibration_, spec);
  }
  static double mean_ratio(const std::vector<ReconstructionTrial>& trials, int level, int iteration) {
    double sum = 0;
    int count = 0;
    for (const ReconstructionTrial& t : trials)
      if (t.level == level) {
        sum += t.residual_rms_um[iteration] / t.input_rms_um;
        ++count;
      }
    return sum / count;
  }
  static Context* ctx_;
  static SystemConfig* config_;
  static Calibration* calibration_;
};
Context* ReconstructionAccuracySmall::ctx_ = nullptr;
SystemConfig* ReconstructionAccuracySmall::config_ = nullptr;
Calibration* ReconstructionAccuracySmall::calibration_ = nullptr;

// The unmodulated pyramid on the small system (magnitude 6): linear to ~0.05 um per actuator, an
// optical gain well under 1 by 0.16 um that unit-gain iterations still overcome, and no convergence
// from 1.3 um (measured ratios 0.2, 0.6 -> 0.04, 0.97 -> 0.74).
TEST_F(ReconstructionAccuracySmall, LinearConvergesWhenSmallAndSaturatesWhenLarge) {
  ReconstructionAccuracySpec spec;
  spec.hddm_sigma_um = {0.04, 0.16, 1.28};
  spec.tt_sigma_mas = {2, 8, 64};
  spec.shapes = 6;
  spec.iterations = 10;
  const std::vector<ReconstructionTrial> trials = measure(spec);
  ASSERT_EQ(trials.size(), 18u);
  for (const ReconstructionTrial& t : trials) {
    EXPECT_EQ(t.residual_rms_um.size(), 10u);
    EXPECT_GT(t.input_rms_um, 0);
  }
  double small = 0, large = 0;
  for (const ReconstructionTrial& t : trials) {
    if (t.level == 0) small += t.input_rms_um;
    if (t.level == 2) large += t.input_rms_um;
  }
  EXPECT_NEAR(large / small, 32, 12) << "input RMS should scale with the level";
  EXPECT_LT(mean_ratio(trials, 0, 0), 0.35) << "one step in the linear regime";
  EXPECT_GT(mean_ratio(trials, 1, 0), 0.4) << "one step at 0.16 um: the optical gain is well under 1";
  EXPECT_LT(mean_ratio(trials, 1, 9), 0.15) << "ten unit-gain steps at 0.16 um should converge";
  EXPECT_GT(mean_ratio(trials, 2, 9), 0.4) << "1.28 um is outside the linear reconstructor's capture range";
}

TEST_F(ReconstructionAccuracySmall, ShapesDependOnTheSeedOnlyNotOnTheBatching) {
  ReconstructionAccuracySpec spec;
  spec.hddm_sigma_um = {0.05, 0.1};
  spec.tt_sigma_mas = {5, 10};
  spec.shapes = 3;
  spec.iterations = 1;
  const auto whole = measure(spec);
  spec.batch = 4;  // two launches, the second partial
  const auto split = measure(spec);
  ASSERT_EQ(split.size(), whole.size());
  for (size_t i = 0; i < whole.size(); ++i) {
    EXPECT_EQ(split[i].level, whole[i].level);
    EXPECT_EQ(split[i].shape, whole[i].shape);
    EXPECT_DOUBLE_EQ(split[i].input_rms_um, whole[i].input_rms_um);
  }
  spec.seed = 2;
  EXPECT_NE(measure(spec)[0].input_rms_um, whole[0].input_rms_um);
  spec.tt_sigma_mas = {5};
  EXPECT_THROW(measure(spec), Error);
}

}  // namespace
}  // namespace strehl
