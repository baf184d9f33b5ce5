// The typed configuration of one AO system, one struct per object. Each struct lists its fields once
// in visit(); the same list drives YAML reading (with validation and unknown-key errors), writing the
// resolved config, and `--set key=value` overrides. Units are in the names.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace strehl {

struct TelescopeConfig {
  double diameter_m = 8.0;
  double obstruction = 0.14;  // central obstruction, fraction of the diameter
  template <class V> void visit(V& v) {
    v.field("diameter_m", diameter_m, "telescope diameter in metres", v.positive());
    v.field("obstruction", obstruction, "central obstruction as a fraction of D", v.range(0.0, 0.99));
  }
};

struct LayerConfig {
  double fraction = 1.0;           // share of the Cn2 integral
  double altitude_m = 0.0;         // no effect on axis; kept for off-axis work
  double wind_speed_mps = 10.0;
  double wind_direction_deg = 0.0; // direction the layer moves towards
  template <class V> void visit(V& v) {
    v.field("fraction", fraction, "Cn2 fraction of this layer", v.positive());
    v.field("altitude_m", altitude_m, "layer altitude in metres", v.at_least(0.0));
    v.field("wind_speed_mps", wind_speed_mps, "wind speed in m/s", v.at_least(0.0));
    v.field("wind_direction_deg", wind_direction_deg, "wind direction in degrees", v.any());
  }
};

struct AtmosphereConfig {
  double r0_m = 0.12;  // total Fried parameter at 500 nm
  double L0_m = 30.0;  // outer scale
  std::vector<LayerConfig> layers = {{0.50, 0, 15, 0}, {0.35, 4000, 15, 20}, {0.15, 10000, 35, 180}};
  template <class V> void visit(V& v) {
    v.field("r0_m", r0_m, "total Fried parameter at 500 nm in metres", v.positive());
    v.field("L0_m", L0_m, "von Karman outer scale in metres", v.positive());
    v.list("layers", layers, "turbulent layers");
  }
};

struct PupilConfig {
  int pixels = 448;  // samples across the pupil diameter
  template <class V> void visit(V& v) { v.field("pixels", pixels, "pupil samples across D", v.range(8, 8192)); }
};

struct WfsConfig {
  double wavelength_um = 0.85;
  int subapertures = 56;              // detector pixels across one pupil image
  int fft_size = 2048;                // focal-plane FFT size (pupil.pixels * padding)
  double field_stop_arcsec = 2.5;     // diameter; 0 = no stop
  std::string field_stop_shape = "round";
  int pupil_separation_px = 56;       // offset of each pupil-image centre from the image centre, detector px
  std::string apex = "pixel";         // pyramid apex and PSF centre on one focal pixel (COMPASS) or "corner"
  double modulation_lambda_over_d = 0.0;
  int modulation_points = 1;
  double valid_fraction = 0.1;        // pupil coverage a detector pixel needs to be measured
  std::string reference = "flat";     // masked-pixel reference: "flat" wavefront image or "uniform" (= 1)
  double magnitude = 9.0;
  double zero_point = 1.7e10;         // photons / m^2 / s in the WFS band
  double throughput = 0.15;
  bool photon_noise = true;
  double read_noise_e = 3.0;
  std::string propagation = "pruned";  // "full": fft_size^2 FFTs; "pruned": separable transforms, pupil images only
  template <class V> void visit(V& v) {
    v.field("wavelength_um", wavelength_um, "WFS wavelength in um", v.positive());
    v.field("subapertures", subapertures, "detector pixels across a pupil image", v.range(2, 1024));
    v.field("fft_size", fft_size, "focal-plane FFT size in pixels", v.range(16, 16384));
    v.field("field_stop_arcsec", field_stop_arcsec, "field-stop diameter in arcsec (0: none)", v.at_least(0.0));
    v.field("field_stop_shape", field_stop_shape, "field-stop shape", v.one_of({"round", "square"}));
    v.field("pupil_separation_px", pupil_separation_px, "pupil-image offset from the centre, detector px", v.range(1, 4096));
    v.field("apex", apex, "pyramid apex position", v.one_of({"pixel", "corner"}));
    v.field("modulation_lambda_over_d", modulation_lambda_over_d, "modulation radius in lambda/D", v.at_least(0.0));
    v.field("modulation_points", modulation_points, "modulation points on the circle", v.range(1, 1024));
    v.field("valid_fraction", valid_fraction, "pupil coverage for a valid pixel", v.range(0.0, 1.0));
    v.field("reference", reference, "masked-pixel reference", v.one_of({"flat", "uniform"}));
    v.field("magnitude", magnitude, "guide-star magnitude", v.range(-5.0, 25.0));
    v.field("zero_point", zero_point, "photons/m^2/s for magnitude 0", v.positive());
    v.field("throughput", throughput, "optical throughput including QE", v.range(0.0, 1.0));
    v.field("photon_noise", photon_noise, "Poisson photon noise", v.any());
    v.field("read_noise_e", read_noise_e, "Gaussian read noise in e- RMS", v.at_least(0.0));
    v.field("propagation", propagation, "pyramid propagation: full FFTs or pruned transforms", v.one_of({"full", "pruned"}));
  }
};

struct DmConfig {
  int actuators = 40;            // across the pupil (Fried geometry)
  double coupling = 0.3;         // influence-function value at one pitch
  double um_per_volt = 0.01;
  double margin_out = 1.44;      // candidate actuators kept within ((n-1)/2 + margin_out) pitches
  double margin_in = 0.0;
  double tt_arcsec_per_volt = 0.0005;
  template <class V> void visit(V& v) {
    v.field("actuators", actuators, "actuators across the pupil", v.range(2, 512));
    v.field("coupling", coupling, "Gaussian influence coupling at one pitch", v.range(0.01, 0.99));
    v.field("um_per_volt", um_per_volt, "HDDM OPD per volt in um", v.positive());
    v.field("margin_out", margin_out, "outer actuator margin in pitches", v.at_least(0.0));
    v.field("margin_in", margin_in, "inner actuator margin in pitches", v.at_least(0.0));
    v.field("tt_arcsec_per_volt", tt_arcsec_per_volt, "tip-tilt stage tilt per volt in arcsec", v.positive());
  }
};

struct ScienceConfig {
  double wavelength_um = 1.6;
  int fft_size = 0;    // 0: the smallest power of two above 2 x pupil pixels (COMPASS)
  int window_px = 0;   // 0: the whole PSF by FFT; W > 0: only the W x W pixels about the axis, by MFT
  template <class V> void visit(V& v) {
    v.field("wavelength_um", wavelength_um, "science wavelength in um", v.positive());
    v.field("fft_size", fft_size, "PSF sampling as an FFT size (0: automatic)", v.range(0, 16384));
    v.field("window_px", window_px, "PSF window about the axis, px (0: whole PSF)", v.range(0, 16384));
  }
};

struct ControlConfig {
  std::string controller = "linear";  // none | linear | unet | unet+linear (integrator on z, SPEC.md section 4)
  double gain_hddm = 0.9;  // the authors' gains at M = 9, r0 = 0.12 (the built-in system)
  double gain_tt = 0.9;
  double tt_gain_factor = 1.0;  // scales the TT entries of z in the integration (experiment 6: 0.1)
  double gain_nl = 0.5;         // g_nl of the U-Net correction (the authors' 0.5 with linear, 0.7 alone)
  std::string unet = "";        // train-unet output folder (unet_best.safetensors, meta.json)
  // The U-Net's convolutions in the loop: fp32; tf32 (GPU, cuDNN formulations); or bf16 (bfloat16
  // weights and inputs with fp32 sums, GEMM formulation, CPU and GPU alike). tf32 and bf16 are the
  // reduced-precision modes: run them beside fp32 on the same seeds for their Strehl cost.
  std::string unet_math = "fp32";
  // How the U-Net's GPU convolutions run in the loop: cuDNN with its heuristic algorithms, cuDNN with
  // measured ones (timed once per shape), im2col + cuBLAS GEMM (fp32 or bf16; tf32 is cuDNN's only), or
  // streamed: gemm with the deep layers' products by our weight-streaming kernel (nn/streamed_gemm.h).
  // implicit: gemm with each level at batch 1 in one kernel (nn/implicit_convolution.h; the
  // GPU's formulation: the CPU runs its sums serially, slowly). auto (the default): the fastest
  // measured for unet_math at batch 1 (unet_conv_in_effect(); profiling/results/critical_path_h100.md).
  std::string unet_conv = "auto";
  // unet_conv with auto resolved: streamed in fp32 (291 against gemm's 351 us on an H200, 306 against
  // 361 on an H100) and bf16 (202 against gemm's 208 us on an H100, forty-eighth session), gemm in tf32
  // (streamed's kernel is fp32).
  std::string unet_conv_in_effect() const {
    if (unet_conv != "auto") return unet_conv;
    return unet_math == "tf32" ? "gemm" : "streamed";
  }
  // The linear reconstruction's command matrix: fp32, or bf16 (its entries rounded to bfloat16, sums in fp32; on the GPU
  // a bf16 matrix of half the bytes, kernels/row_major_gemv.h): with unet_math bf16, the critical path's bf16 mode.
  std::string linear_math = "fp32";
  // gemm and streamed: each BatchNorm, bias and activation inside the im2col, concat or col2im kernel
  // next to it (nn/unet.h, UNetConfig::fused; the same bits). false: layer by layer, for comparison.
  bool unet_fused = true;
  int delay_frames = 2;      // WFS exposure to command on the mirror, in frames (paper: 2; 0 = reference)
  double clip_v = 1000.0;    // HDDM command clip
  int filtered_modes = 100;  // highest HDDM modes dropped from the command matrix
  double actuator_threshold = 0.3;
  template <class V> void visit(V& v) {
    v.field("controller", controller, "controller", v.one_of({"none", "linear", "unet", "unet+linear"}));
    v.field("gain_hddm", gain_hddm, "integrator gain of the HDDM", v.range(0.0, 2.0));
    v.field("gain_tt", gain_tt, "integrator gain of the TT stage", v.range(0.0, 2.0));
    v.field("tt_gain_factor", tt_gain_factor, "factor on the TT gain", v.range(0.0, 10.0));
    v.field("gain_nl", gain_nl, "gain of the U-Net correction", v.range(0.0, 2.0));
    v.field("unet", unet, "train-unet output folder for the unet controllers", v.any());
    v.field("unet_math", unet_math, "U-Net inference math in the loop", v.one_of({"fp32", "tf32", "bf16"}));
    v.field("linear_math", linear_math, "command matrix precision of the linear reconstruction", v.one_of({"fp32", "bf16"}));
    v.field("unet_conv", unet_conv, "U-Net GPU convolution formulation in the loop",
            v.one_of({"auto", "heuristic", "measured", "gemm", "streamed", "implicit"}));
    v.field("unet_fused", unet_fused, "U-Net eval forward with fused BatchNorm and activations (gemm, streamed, implicit)", v.any());
    v.field("delay_frames", delay_frames, "frames from WFS exposure to mirror (0: same-frame reference)", v.range(0, 3));
    v.field("clip_v", clip_v, "HDDM command clip in volts", v.positive());
    v.field("filtered_modes", filtered_modes, "HDDM modes dropped from the command matrix", v.range(0, 100000));
    v.field("actuator_threshold", actuator_threshold, "imat column-norm threshold for valid actuators", v.range(0.0, 1.0));
  }
};

struct UNetConfigSection {
  int base_width = 64;          // pix2pix ngf; the paper's 64
  int levels = 6;               // 64 x 64 down to 1 x 1
  int batch = 32;
  double learning_rate = 2e-4;
  double adam_beta1 = 0.5;      // pix2pix's Adam betas (0.5, 0.999)
  double plateau_factor = 0.2;  // learning rate x this after `patience` epochs without improvement
  int patience = 5;
  int early_stop = 20;          // epochs without improvement before stopping
  int max_epochs = 1000;
  std::string math = "fp32";   // training convolutions: strict fp32, or tf32 tensor cores (GPU)
  // How the GPU runs the training convolutions: gemm (the default): im2col + cuBLAS GEMMs forward and
  // backward, the CPU's formulation (in `math`); or cuDNN's deterministic algorithms. On an H100 the
  // batch-32 step takes 4.21 ms by gemm, 11.26 ms by cuDNN, 7.82 ms in PyTorch (strict fp32, the
  // twenty-ninth session; profiling/results/nn_h100.md).
  std::string conv = "gemm";
  template <class V> void visit(V& v) {
    v.field("base_width", base_width, "U-Net base width (channels of the first level)", v.range(1, 1024));
    v.field("levels", levels, "U-Net levels (the input is 2^levels px)", v.range(1, 10));
    v.field("batch", batch, "training batch", v.range(1, 65536));
    v.field("learning_rate", learning_rate, "Adam learning rate", v.positive());
    v.field("adam_beta1", adam_beta1, "Adam beta1 (beta2 is 0.999)", v.range(0.0, 0.9999));
    v.field("plateau_factor", plateau_factor, "learning-rate factor on a plateau", v.range(0.0, 1.0));
    v.field("patience", patience, "epochs without improvement before the learning rate drops", v.range(0, 100000));
    v.field("early_stop", early_stop, "epochs without improvement before training stops", v.range(1, 100000));
    v.field("max_epochs", max_epochs, "most epochs", v.range(1, 1000000));
    v.field("math", math, "training math (GPU convolutions; the loop always runs fp32)", v.one_of({"fp32", "tf32"}));
    v.field("conv", conv, "training convolutions on the GPU", v.one_of({"cudnn", "gemm"}));
  }
};

// Changing conditions during SAC training (SPEC.md section 6, experiment 7): at `frame` every
// environment (agents, baselines, scratch) gets the new wind or r0; the agents' replay rings are
// emptied (and their Adam moments, if reset_optimisers), and, with `scratch`, A fresh agents start
// learning on A more environments of the same seeds that ran the integrator alone until then.
struct SacChangeConfig {
  int frame = 0;                        // frames before the change (0: no change; the paper: 30000)
  std::string kind = "none";            // none | wind_direction | wind_speed | r0
  double wind_direction_offset_deg = 90.0;             // wind_direction: added to every layer's direction
  std::vector<double> wind_speeds_mps = {30, 30, 40};  // wind_speed: the new speed of each layer
  double r0_m = 0.16;                   // r0: the new total r0 at 500 nm
  bool reset_optimisers = false;        // also zero the agents' Adam moments and steps at the change
  bool scratch = true;                  // add A agents trained from scratch from the frame after the change
  bool explore_always = true;           // with a change: sampled actions all run long (explore_frames unused)
  template <class V> void visit(V& v) {
    v.field("frame", frame, "frames before the conditions change (0: no change)", v.range(0, 100000000));
    v.field("kind", kind, "what changes", v.one_of({"none", "wind_direction", "wind_speed", "r0"}));
    v.field("wind_direction_offset_deg", wind_direction_offset_deg, "wind_direction: degrees added to every layer",
            v.range(-360.0, 360.0));
    v.field("wind_speeds_mps", wind_speeds_mps, "wind_speed: new speed of each layer in m/s", v.at_least(0.0));
    v.field("r0_m", r0_m, "r0: new total r0 at 500 nm in metres", v.positive());
    v.field("reset_optimisers", reset_optimisers, "also reset the agents' Adam moments at the change", v.any());
    v.field("scratch", scratch, "add agents trained from scratch after the change", v.any());
    v.field("explore_always", explore_always, "with a change: sampled actions for the whole run", v.any());
  }
  bool active() const { return kind != "none"; }
  // What is wrong across the fields (empty: nothing), for a system of `layers` turbulent layers.
  std::string problem(int layers) const {
    if (active() && frame < 1)
      return "sac.change.kind = '" + kind + "' needs sac.change.frame >= 1 (the frame of the change, e.g. 30000)";
    if (!active() && frame != 0)
      return "sac.change.frame = " + std::to_string(frame) +
             " needs sac.change.kind: one of wind_direction, wind_speed, r0 (or frame 0 for no change)";
    if (kind == "wind_speed" && int(wind_speeds_mps.size()) != layers)
      return "sac.change.wind_speeds_mps has " + std::to_string(wind_speeds_mps.size()) + " value(s) for " +
             std::to_string(layers) + " atmosphere.layers: give one speed in m/s per layer, e.g. [30, 30, 40]";
    return {};
  }
};

// The SAC predictive controller and its training schedule (SPEC.md section 5; the authors' README run).
struct SacConfigSection {
  int frames = 60000;
  int explore_frames = 30000;   // sampled actions before this frame, the mean action from it
  int update_frames = 60000;    // SAC updates run before this frame (the authors: the whole run)
  int batch = 256;
  int replay = 50000;           // transitions per agent
  double gamma = 0.1, tau = 0.005;
  double learning_rate = 3e-4;  // actor, critics and alpha
  double initial_alpha = 0.2;
  int hidden = 64;              // conv filters of the policy (3 layers) and of each critic (2 layers)
  double freedom_v = 10.0;      // action scale: 10 V = 0.1 um on the HDDM, 0.005 arcsec on TT
  double reward_scale = 10.0;
  double penalty_weight = 1e-5; // neighbour penalty per volt^2 (the paper: 1e-5 at M = 9, 1e-4 at M = 0)
  // networks' GPU convolutions: fp32, tf32, or bf16 (mixed precision: the trunks' activations and
  // convolutions in bfloat16 with fp32 sums, fp32 weights, heads and losses; on the CPU too)
  std::string math = "fp32";
  // cuDNN algorithm choice: measured (timed once per shape, as PyTorch's cudnn.benchmark) or heuristic
  std::string conv_algorithms = "measured";
  // activations' memory layout: nchw, nhwc (channels-last, the layout of cuDNN's TF32 tensor-core kernels),
  // or auto: nhwc with tf32 and bf16, nchw with fp32 (measured on an H100: NHWC is 1.29x faster in TF32 and
  // 1.51x slower in fp32, profiling/results/sac_speed.md)
  std::string layout = "auto";
  bool channels_last() const { return layout == "nhwc" || (layout == "auto" && math != "fp32"); }
  // GPU, train-rl with several agents: each agent acts and updates on its own CUDA stream, forked from
  // and joined to the environments' stream, so that the agents' kernels overlap (the same bits).
  bool agent_streams = true;  // 3 agents: 36.2 ms a frame against 41.3 on one stream (H100, TF32)
  // GPU, with agent_streams: a frame's updates run on beside the next frame's env step, reconstruction
  // and state, and the agents act once they are done (the same bits); agent streams then also for one
  // learning agent (evaluation keeps one agent on the environments' stream). With agent_streams false
  // everything runs on one stream in order, and this has no effect.
  // H100, bf16: 3 agents 18.47 ms a frame against 18.76, 1 agent 7.16 against 7.29 (thirty-third session).
  bool overlap_updates = true;
  SacChangeConfig change;       // experiment 7
  template <class V> void visit(V& v) {
    v.field("frames", frames, "training frames", v.range(1, 100000000));
    v.field("explore_frames", explore_frames, "frames of sampled actions, then the mean action", v.range(0, 100000000));
    v.field("update_frames", update_frames, "frames with SAC updates", v.range(0, 100000000));
    v.field("batch", batch, "SAC batch", v.range(1, 65536));
    v.field("replay", replay, "replay capacity per agent, transitions", v.range(1, 100000000));
    v.field("gamma", gamma, "discount", v.range(0.0, 1.0));
    v.field("tau", tau, "soft target update rate", v.range(0.0, 1.0));
    v.field("learning_rate", learning_rate, "Adam learning rate of actor, critics and alpha", v.positive());
    v.field("initial_alpha", initial_alpha, "initial entropy temperature", v.positive());
    v.field("hidden", hidden, "conv filters per layer", v.range(1, 4096));
    v.field("freedom_v", freedom_v, "action scale in volts", v.positive());
    v.field("reward_scale", reward_scale, "reward scale", v.positive());
    v.field("penalty_weight", penalty_weight, "neighbour penalty weight per volt^2", v.range(0.0, 1e6));
    v.field("math", math, "convolutions of the SAC networks", v.one_of({"fp32", "tf32", "bf16"}));
    v.field("conv_algorithms", conv_algorithms, "cuDNN algorithms of the SAC networks: timed once per shape, or heuristic",
            v.one_of({"measured", "heuristic"}));
    v.field("layout", layout, "SAC networks' activation layout: auto, nchw, or nhwc (channels-last)",
            v.one_of({"auto", "nchw", "nhwc"}));
    v.field("agent_streams", agent_streams, "each agent on its own CUDA stream (GPU, several agents; ignored on the CPU)", v.any());
    v.field("overlap_updates", overlap_updates,
            "a frame's updates beside the next frame's env step (GPU, with agent_streams; no effect without them or on the CPU)",
            v.any());
    v.section("change", change);
  }
};

struct LoopConfig {
  double frame_s = 1e-3;
  int frames = 5000;
  int frames_cpu = 1000;     // default frame count when running on the CPU (a paper-size frame is slow there)
  int window_frames = 1000;  // Strehl logging window
  int envs = 1;
  uint32_t seed = 1234;
  template <class V> void visit(V& v) {
    v.field("frame_s", frame_s, "loop period in seconds", v.positive());
    v.field("frames", frames, "frames to run", v.range(1, 100000000));
    v.field("frames_cpu", frames_cpu, "frames to run by default on the CPU", v.range(1, 100000000));
    v.field("window_frames", window_frames, "frames per logged Strehl window", v.range(1, 100000000));
    v.field("envs", envs, "parallel environments", v.range(1, 4096));
    v.field("seed", seed, "base seed; environment e uses seed + e", v.any());
  }
};

struct SystemConfig {
  std::string name = "paper";
  TelescopeConfig telescope;
  PupilConfig pupil;
  AtmosphereConfig atmosphere;
  WfsConfig wfs;
  DmConfig dm;
  ScienceConfig science;
  ControlConfig control;
  UNetConfigSection unet;
  SacConfigSection sac;
  LoopConfig loop;
  template <class V> void visit(V& v) {
    v.field("name", name, "system name", v.any());
    v.section("telescope", telescope);
    v.section("pupil", pupil);
    v.section("atmosphere", atmosphere);
    v.section("wfs", wfs);
    v.section("dm", dm);
    v.section("science", science);
    v.section("control", control);
    v.section("unet", unet);
    v.section("sac", sac);
    v.section("loop", loop);
  }
};

}  // namespace strehl
