// strehl bench conv: one cuDNN convolution of each SAC network shape (batch 256, 40 x 40, 3 x 3:
// 10 -> 64, 11 -> 64, 64 -> 64, 64 -> 1) forward, backward-data and backward-filter, in every
// formulation the layers could use: NCHW or NHWC tensors, strict fp32 or TF32, heuristic or measured
// (cudnnFind) algorithms, and bf16 NHWC (fp32 sums). Medians of CUDA-event timings and the achieved TFLOP/s, to choose the
// formulation by measurement before the layers adopt it. A benchmark, never a test; GPU only.
#include <cstdio>
#include <exception>
#include <iostream>

#include "apps/bench_support.h"
#include "apps/cli_common.h"
#include "engine/core/csv_writer.h"
#include "engine/core/timer.h"
#include "kernels/bfloat16.h"
#include "nn/cudnn_convolution.h"

namespace strehl::cli {

namespace {

struct BenchConvOptions {
  CommonOptions common;
  int batch = 256, runs = 50;
};

template <class Op>
double median_ms(DeviceTimer& timer, int runs, Op op) {
  for (int i = 0; i < 3; ++i) op();
  std::vector<double> t;
  for (int i = 0; i < runs; ++i) {
    timer.start();
    op();
    t.push_back(timer.stop_ms());
  }
  return summarise(t).median;
}

void bench_conv(const BenchConvOptions& o) {
  Session s = open_session(o.common);
  const Context& ctx = *s.context;
  STREHL_REQUIRE(ctx.on_gpu(), "bench conv times cuDNN convolutions and needs a GPU (this run is on ", device_name(ctx.device()),
                 "); the CPU layers are im2col + GEMM");
  const int B = o.batch, G = 40;
  struct Layer {
    const char* name;
    int in, out;
  };
  // The first layers also with their inputs zero-padded to 12 and 16 channels: whether NHWC
  // tensor-core kernels want a channel count that is a multiple of 4 or 8.
  const Layer layers[] = {{"policy.0 10->64", 10, 64}, {"critic.0 11->64", 11, 64}, {"first 12->64", 12, 64},
                          {"first 16->64", 16, 64}, {"hidden 64->64", 64, 64}, {"head 64->1", 64, 1}};
  std::printf("bench conv: batch %d, %d x %d, 3 x 3, %d runs each, %s\n", B, G, G, o.runs,
              describe_device(ctx.device()).c_str());
  std::unique_ptr<CsvWriter> csv;
  if (!o.common.out.empty()) {
    prepare_output_dir(o.common.out);
    csv = std::make_unique<CsvWriter>(o.common.out + "/bench_conv.csv",
                                      std::vector<std::string>{"layer", "layout", "math", "algorithms", "forward_ms",
                                                               "backward_data_ms", "backward_filter_ms", "forward_tflops",
                                                               "plan"});
  }
  DeviceTimer timer(ctx);
  for (const Layer& l : layers) {
    const nn::Dims x{B, l.in, G, G}, y{B, l.out, G, G};
    const auto in = Buffer<float>::from_host(ctx, {int64_t(x.count())}, uniform(x.count(), 1, -1, 1));
    const auto w = Buffer<float>::from_host(ctx, {int64_t(l.out) * l.in * 9}, uniform(size_t(l.out) * l.in * 9, 2, -0.1f, 0.1f));
    auto out = Buffer<float>::zeros(ctx, {int64_t(y.count())});
    auto dx = Buffer<float>::zeros(ctx, {int64_t(x.count())});
    auto dw = Buffer<float>::zeros(ctx, {int64_t(l.out) * l.in * 9});
    const double flop = 2.0 * double(y.count()) * l.in * 9;
    // bf16 operands (NHWC only): the same values rounded, in buffers of their own.
    Buffer<bfloat16_bits> in_bf16(ctx, {int64_t(x.count())}), w_bf16(ctx, {int64_t(l.out) * l.in * 9}),
        out_bf16(ctx, {int64_t(y.count())}), dx_bf16(ctx, {int64_t(x.count())}), dw_bf16(ctx, {int64_t(l.out) * l.in * 9});
    convert_to_bfloat16(ctx, x.count(), in.data(), in_bf16.data());
    convert_to_bfloat16(ctx, w_bf16.size(), w.data(), w_bf16.data());
    ctx.fill_zero(out_bf16.data(), sizeof(bfloat16_bits) * out_bf16.size());
    enum class Math { fp32, tf32, bf16 };
    for (bool nhwc : {false, true})
      for (Math math : {Math::fp32, Math::tf32, Math::bf16})
        for (bool measured : {false, true}) {
          if (math == Math::bf16 && !nhwc) continue;  // cuDNN's bf16 kernels are channels-last
          const bool bf16 = math == Math::bf16;
          nn::CudnnConvolution conv;
          nn::ConvolutionShape shape{x, l.out, 3, 3, 1, 1, math == Math::tf32, nhwc, measured, bf16};
          try {
            conv.prepare(ctx, shape);
          } catch (const std::exception& e) {  // e.g. a shape with no bf16 kernel: say so, time the rest
            std::printf("  %-16s %s: not available (%s)\n", l.name, bf16 ? "bf16" : "fp32/tf32", e.what());
            continue;
          }
          const void* xi = bf16 ? static_cast<const void*>(in_bf16.data()) : in.data();
          const void* wi = bf16 ? static_cast<const void*>(w_bf16.data()) : w.data();
          void* yo = bf16 ? static_cast<void*>(out_bf16.data()) : out.data();
          void* dxo = bf16 ? static_cast<void*>(dx_bf16.data()) : dx.data();
          void* dwo = bf16 ? static_cast<void*>(dw_bf16.data()) : dw.data();
          const double f = median_ms(timer, o.runs, [&] { conv.forward(ctx, xi, wi, yo, 0.f); });
          const double d = median_ms(timer, o.runs, [&] { conv.backward_data(ctx, wi, yo, dxo, 0.f); });
          const double k = median_ms(timer, o.runs, [&] { conv.backward_filter(ctx, xi, yo, dwo, 0.f); });
          const char* layout = nhwc ? "nhwc" : "nchw";
          const char* math_name = math == Math::fp32 ? "fp32" : math == Math::tf32 ? "tf32" : "bf16";
          const char* algos = measured ? "measured" : "heuristic";
          std::printf("  %-16s %s %s %-9s  fwd %7.3f ms (%5.1f TFLOP/s)  bwd-data %7.3f ms  bwd-filter %7.3f ms  [%s]\n",
                      l.name, layout, math_name, algos, f, flop / f * 1e-9, d, k, conv.describe().c_str());
          if (csv)
            csv->row({l.name, layout, math_name, algos, csv_value(f), csv_value(d), csv_value(k), csv_value(flop / f * 1e-9),
                      conv.describe()});
        }
  }
}

}  // namespace

void register_bench_conv(CLI::App* bench) {
  auto o = std::make_shared<BenchConvOptions>();
  auto* cmd = bench->add_subcommand("conv", "one cuDNN convolution per SAC layer shape: NCHW/NHWC, fp32/TF32/bf16, heuristic/measured");
  add_common_options(cmd, o->common, false, "directory for bench_conv.csv");
  cmd->add_option("--batch", o->batch, "batch (default 256, the SAC update's)")->check(CLI::Range(1, 4096));
  cmd->add_option("--runs", o->runs, "timed runs per figure (default 50)")->check(CLI::Range(1, 100000));
  cmd->callback([o] { bench_conv(*o); });
}

}  // namespace strehl::cli
