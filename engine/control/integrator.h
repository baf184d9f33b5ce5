// The linear integrator of the paper's baseline: c_t = -cmat s_t, C_t = clip(F(C_{t-1} + g c_t)) with
// F the modal filter (Btt_f P_f: removes HDDM piston, tip/tilt and the filtered modes) and separate HDDM
// and TT gains (per environment), the TT entries of z times control.tt_gain_factor in the integration
// (experiment 6; z() itself keeps the full TT gain), then a delay line so that
// the command computed from the exposure of frame k is on the mirrors at frame k + delay_frames.
// Delay 0 (the non-physical reference of experiment 5) hands C_t out at once: ClosedLoop then applies
// it to the science exposure of the same frame. Batched over environments; the products are GEMMs.
#pragma once
#include <Eigen/Dense>
#include <memory>

#include "engine/calibration/calibration.h"
#include "engine/config/system_config.h"
#include "engine/control/correction_source.h"
#include "engine/core/carried_state.h"
#include "engine/core/buffer.h"
#include "kernels/bfloat16.h"

namespace strehl {

class Integrator {
 public:
  Integrator(const Context& ctx, const ControlConfig& config, const CommandMatrix& cmat, const ModalBasis& basis,
             int hddm_actuators, int envs);

  // Integrates this frame's signals (envs x measurements, on the device) and advances the delay line:
  // z = g (-cmat s) (+ g_nl c_nl when `nonlinear`, envs x (n + 2) volts, is given: the U-Net's
  // correction of SPEC.md section 4), C_t = clip(F(C_{t-1} + z)).
  void update(const float* measurement, const float* nonlinear = nullptr);
  // The same in two halves, for a controller that acts on z before the integration (the SAC agent):
  // reconstruct() computes z (kept in z()); integrate(residual) makes C_t = clip(F(C_{t-1} + z +
  // residual)), residual (envs x (n + 2) volts, device) optional, and advances the delay line.
  void reconstruct(const float* measurement, const float* nonlinear = nullptr);
  // The same with the non-linear correction of `camera` from `nonlinear` (the U-Net). On the GPU
  // the linear product runs on a second stream of the integrator's, beside the U-Net: the two read
  // the same exposure and nothing else, and the product is a weight-streaming pass the U-Net's
  // batch-1 kernels leave the memory bandwidth for. The same bits as reconstruct(measurement, c_nl).
  void reconstruct(const float* measurement, CorrectionSource& nonlinear, const float* camera);
  // reconstruct()'s two halves (public: CUDA device lambdas need accessible enclosing functions):
  // correction = -cmat s (or 0 with the linear term off) on `on`, then z from it (+ g_nl c_nl).
  void linear_correction(const Context& on, const float* measurement);
  void combine(const float* nonlinear);
  void integrate(const float* residual = nullptr);
  // integrate(residual) for a caller whose residual comes filtered, F residual (the SAC action's increment through a
  // map composed with F: SacActionMap::filtered_increment), in two halves: prefilter() makes b = F(C_{t-1} + z) after
  // reconstruct() (on the GPU on a second stream, so that it runs beside the work that makes the residual), and
  // integrate_prefiltered(f) C_t = clip(b + f) (f: envs x (n + 2), device; null: 0) and advances the delay line. So
  // the residual's side of the frame runs one product and one pass fewer; C_t is the same sum in another order.
  void prefilter();
  void integrate_prefiltered(const float* filtered_residual);
  // integrate_prefiltered(M x) for M ((n + 2) x k, row-major) and x (envs columns of k values, contiguous; both on the
  // device): on the GPU at up to kRowMajorGemvMaxColumns environments the product's row sums go into the delay line as
  // they come, one kernel (kernels/row_major_gemv_rows.h); elsewhere the product, then the pass. The same bits either
  // way. The SAC action's F da straight from the policy's maps (SacActionMap::filtered_increment_matrix).
  void integrate_prefiltered_product(const float* matrix, int k, const float* x);
  // Their last part: C_t = clip(v) into the state and the delay line, v = filtered[i] (+ addend[i]) for every entry.
  void clip_into_delay_line(const float* filtered, const float* addend);
  // F, the modal filter: (n + 2) x (n + 2).
  const Eigen::MatrixXd& filter_matrix() const { return filter_matrix_; }
  // z of the last reconstruct(): envs x (n + 2) volts, HDDM then TT (the gained reconstruction).
  const float* z() const { return z_.data(); }
  // C_t of the last integrate() (before the delay line): envs x (n + 2) volts.
  const float* command() const { return command_.data(); }
  // Per-environment gain of the non-linear correction (default control.gain_nl).
  void set_nonlinear_gains(const std::vector<double>& gain_nl);
  // Off: the linear term is skipped (controller "unet": the U-Net alone). Set it before the first
  // update: ClosedLoop replays its update as a CUDA graph, which keeps the choice made at capture.
  void set_linear_enabled(bool enabled) { linear_enabled_ = enabled; }
  // Per-environment gains (envs values each; control.tt_gain_factor still applies in the integration).
  void set_gains(const std::vector<double>& gain_hddm, const std::vector<double>& gain_tt);
  int delay_frames() const { return config_.delay_frames; }
  // Commands to apply at the next frame: envs x hddm_actuators and envs x 2 volts, on the device.
  const float* hddm_commands() const { return hddm_.data(); }
  const float* tt_commands() const { return tt_.data(); }
  int envs() const { return envs_; }
  // What carries from one frame to the next: C_t, the delay line and the commands it hands out.
  std::vector<CarriedState> carried_state();

 private:
  // out = alpha M in for every env; M (rows x cols) column-major or row-major (gemm_row_major).
  void batched_gemm(const Context& on, int rows, int cols, float alpha, const float* matrix, bool row_major,
                    const float* in, float* out) const;
  const Context& side();  // side_, made at first use, or ctx_ (CPU, STREHL_FORKED_RECON=0)
  void take_prefiltered();  // integrate_prefiltered*'s check that prefilter() ran, and the wait for its stream
  const Context& ctx_;
  std::unique_ptr<Context> side_;  // GPU: the linear product's stream beside the U-Net (made at first use)
  bool prefiltered_ = false;       // prefilter() has run on the side since the last integrate_prefiltered()
  Eigen::MatrixXd filter_matrix_;
  ControlConfig config_;
  int hddm_actuators_, envs_, measurements_;
  bool linear_enabled_ = true;
  Buffer<float> nonlinear_gains_;       // envs
  // The command matrix, (n+2) x m: column-major for cuBLAS, or on the GPU row-major (cmat_row_major_) for
  // kernels/row_major_gemv.h's long rows: in fp32 with STREHL_LONG_ROW_GEMV, in bf16 (cmat_bf16_) always. On the CPU a
  // bf16 matrix is its rounded values as floats. F (n+2) x (n+2) row-major.
  Buffer<float> cmat_, filter_;
  Buffer<bfloat16_bits> cmat_bf16_;
  bool cmat_row_major_ = false;
  int linear_blocks_ = 0;  // the GPU's narrow product (STREHL_LINEAR_BLOCKS): at most this many blocks; 0: none
  Buffer<float> correction_, z_, filtered_; // envs x (n+2): -cmat s, the gained z, F C
  Buffer<float> summed_, prefiltered_sums_;  // envs x (n+2): C_{t-1} + z, F of it (prefilter)
  Buffer<float> gains_;                 // envs x 2: HDDM, TT
  Buffer<float> command_;               // envs x (n+2): C_t
  Buffer<float> ring_;                  // delay line: delay x envs x (n+2), slot 0 the oldest
  Buffer<float> hddm_, tt_;
};

}  // namespace strehl
