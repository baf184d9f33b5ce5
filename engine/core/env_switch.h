// Benchmark switches: STREHL_<NAME>=1 or =0 in the environment turns one of our GPU formulations on
// or off in the same binary (the other one runs instead), so that a benchmark times both on the same
// card in one call. A formulation not yet timed on a GPU stays off by default. Counts (EnvCount: STREHL_<NAME>=N) size
// one, such as the linear product's blocks. Callers read theirs once per process; the benchmarks print them all
// (describe_env_switches) beside their figures.
#pragma once
#include <cstdlib>
#include <string>

#include "engine/core/error.h"

namespace strehl {

struct EnvSwitch {
  const char* variable;
  bool by_default;
};

// A benchmark count: STREHL_<NAME>=N in the environment (a whole number from 0 to at most), by_default otherwise (which
// may be outside that range: "unset", for the caller's own choice).
struct EnvCount {
  const char* variable;
  int by_default, at_most;
};

// bias + ReLU in cuDNN's convolution, ReLU backward with the bias gradient (nn/channel_bias.h)
inline constexpr EnvSwitch kFusedReluPasses{"STREHL_FUSED_RELU", true};
// the SAC heads' NHWC products on our kernels instead of cuBLAS (nn/tap_convolution.h)
inline constexpr EnvSwitch kTapKernels{"STREHL_TAP_KERNELS", false};
// small-batch convolutions by the direct kernel instead of im2col + GEMM (nn/direct_convolution.h)
inline constexpr EnvSwitch kDirectConvolution{"STREHL_DIRECT_CONV", false};

// the SAC update replayed as one CUDA graph (rl/sac_agent.h); on since the tenth session's H200 call:
// the same bits as eager updates, 0.4-0.7 ms faster (profiling/results/sac_speed.md section 12)
inline constexpr EnvSwitch kSacUpdateGraph{"STREHL_SAC_GRAPH", true};

// the SAC heads' tap GEMMs on TF32 tensor cores with sac.math tf32 or bf16, instead of strict fp32
// (nn/tap_convolution.h; 2.0 ms of the bf16 update ran on FFMA kernels, H200 ncu). On since the
// twenty-ninth session's H100 call: its parity cases pass, the bf16 update 6.90 -> 6.70 ms, the tf32
// one 9.85 -> 9.66 ms (profiling/results/sac_speed.md section 14). Strict fp32 never uses it.
inline constexpr EnvSwitch kTf32Heads{"STREHL_TF32_HEADS", true};

// our kernels as programmatic dependent launches (kernels/dependent_launch.h): each may be scheduled
// while the one before it drains. Off: on an H100 it saved 3-5 us on the gemm paths and cost 9-11 us on the
// implicit ones (twenty-ninth session; profiling/results/critical_path_h100.md). In the forty-sixth session it
// took 8-9 us off the default paths on an H100 and 5-8 us on an H200, but with the tiled policy kernel (below)
// it made them 6-12 us slower (H200: fp32 248 -> 254 us, bf16 212 -> 224 us), and the SAC update 0.5% faster.
inline constexpr EnvSwitch kDependentLaunch{"STREHL_PDL", false};

// batch-1 3x3 convolutions (the SAC policy acting: trunk and heads) by the implicit kernel, bias and
// ReLU in its epilogue (nn/implicit_convolution.h), instead of im2col + GEMM. Off: with the implicit U-Net it
// took the fp32 path from 349-350 to 334-339 us on an H100 (twenty-ninth session), but the gemm U-Net with the
// gemm policy is faster still (profiling/README.md).
inline constexpr EnvSwitch kImplicitConvolution{"STREHL_IMPLICIT_CONV", false};

// strict-fp32 NCHW 3x3 layers from at most 16 channels at a training batch (the SAC networks' first
// stages) by our kernels, forward and weight gradient, instead of cuDNN (nn/thin_convolution.h). On since
// the thirty-third session's H100 call: its GPU cases give the CPU twin's bits, the 48 GPU cases pass with
// it, and the strict-fp32 update takes 19.70 ms against 21.47 (profiling/results/sac_speed.md section 18).
inline constexpr EnvSwitch kThinConvolution{"STREHL_THIN_CONV", true};

// the linear reconstruction on a stream of its own beside the U-Net (engine/control/integrator.h); 0 puts
// both on one stream. The thirty-fifth session's H100 timeline showed the two branches apart, yet one stream
// made the batch-1 critical path 5-7 us slower in the same call (critical_path_h100.md, last section): on.
inline constexpr EnvSwitch kForkedReconstruction{"STREHL_FORKED_RECON", true};

// the GPU's dense products by measured cuBLASLt algorithms, the fastest of the heuristic's candidates and
// cuBLAS's own call timed per shape on first use (engine/core/tuned_gemm.h). Off: in the thirty-seventh
// session's H100 call the bf16 critical path got 11-18 us slower with it, the fp32 one 5-21 us faster, the
// SAC update and U-Net step moved by 1-3% (profiling/results/critical_path_h100.md, last section).
inline constexpr EnvSwitch kTunedGemm{"STREHL_TUNED_GEMM", false};

// the implicit convolution's products on tensor cores by mma.sync instead of the lanes' FMAs, which the
// twenty-ninth session's ncu found it bound by (nn/implicit_convolution.h): the bf16 implicit U-Net's levels
// (control.unet_conv: implicit) in bf16, and the batch-1 3x3 policy layers (with STREHL_IMPLICIT_CONV) in
// 3xTF32. Off: its first plan was correct on an H100 but slow (652 us path, 8-128 blocks a level); the
// mended one took 412 us on an H200 against gemm bf16's 249 (thirty-eighth session).
inline constexpr EnvSwitch kImplicitTensorCores{"STREHL_IMPLICIT_MMA", false};

// the tensor-core plans (STREHL_IMPLICIT_MMA) aim at one block an SM instead of two: about half the chunks,
// so fewer cross-block sums and twice the steps a warp, where the forty-first session's ncu found the levels
// waiting on each block's fixed chain of latencies (2 steps a warp). On: on an H200 it took the tensor-core
// path from 402 to 353 us, the levels it replans 5-17 us faster under ncu (forty-second session); =0 plans for two.
inline constexpr EnvSwitch kTensorOneBlockAnSm{"STREHL_MMA_ONE_BLOCK", true};

// the streamed product's split sums by the last block of each row block to finish, in the product's own kernel
// (nn/streamed_gemm.h), instead of a second kernel after it: under ncu those took 3-4 us each, six times in the
// streamed fp32 path (H200, forty-third session). Its cases pass on the GPU, but it is slower: on an H200 the path
// took 293.6 / 293.8 us with it against 292.3 / 289.9 us without in fp32, 261.0 / 260.5 against 258.0 / 257.8 in bf16
// (forty-fourth session, twice each): one block summing a row block's chunks serially costs more than the second
// kernel, which sums every value in parallel and whose launch the graph's dependent launch hides. So off.
inline constexpr EnvSwitch kStreamedOneKernel{"STREHL_STREAMED_ONE_KERNEL", false};

// the streamed product gathers its operand as it reads it (nn/gathered_operand.h): the columns of the U-Net's deep
// convolutions (im2col: _IM2COL) and the transformed concat its deep transposed convolutions take (_CONCAT), so that
// those kernels (22.7 us of im2col and 9.9 us of concat under ncu, H200, forty-third session) do not run. The same
// bits either way (its GPU cases pass). Every row block of a product gathers and transforms the same chunk of x again
// before its weights stream: 16 row blocks on a deep convolution, 128-256 on a deep transposed one. Timed each alone
// on an H200 (forty-fifth session, twice, CUDA graph median): the im2col gather takes the fp32 path from 293.7 / 293.5
// to 291.3 / 287.0 us and streamed bf16 from 262.4 / 260.3 to 258.1 / 255.5, so it is on; the concat gather makes
// them 313.3 / 311.3 and 278.3 / 277.8, so it is off. With the staging ahead (STREHL_STREAMED_STAGE_AHEAD) the stored
// operand stages fast and the gathered one is bound by its instructions (ncu, forty-eighth session): on an H200 bf16
// streamed took 189.5 / 188.0 us with the columns stored against 192.3 / 191.4 gathered, fp32 224.7 / 224.9 against
// 223.8 / 224.4. So the im2col gather runs in fp32 only (nn/conv2d.cpp); bf16 stores its columns.
inline constexpr EnvSwitch kStreamedGatherIm2col{"STREHL_STREAMED_GATHER_IM2COL", true};
inline constexpr EnvSwitch kStreamedGatherConcat{"STREHL_STREAMED_GATHER_CONCAT", false};

// the U-Net's fused inference forward leaves a deep-to-shallow level's output as its transposed convolution's columns,
// and the next level's concat sums each value's taps as it reads it (nn/gathered_operand.h's Col2imImage): five
// col2im kernels fewer a frame (4.4-5.2 us each under ncu, H200, forty-third session). The same bits (its GPU cases
// pass both ways). On an H200 (forty-fifth session, twice, CUDA graph median) it takes 8-9 us off every formulation:
// streamed fp32 285.0 / 285.8 -> 276.5 / 277.1 us, gemm bf16 247.2 / 246.7 -> 238.3 / 237.9 us. So on.
inline constexpr EnvSwitch kConcatCol2im{"STREHL_CONCAT_COL2IM", true};
// with it, a streamed transposed convolution whose columns the next concat reads leaves its split product's chunk sums
// unsummed, and the concat adds them as it reads them (SplitSums, nn/gathered_operand.h): the three deep levels' second
// kernels (2.7-3.2 us each under ncu, H200, forty-fifth session) do not run. The same bits (its GPU cases pass). On an
// H200 (forty-sixth session, twice) it takes the fp32 path from 276.7 / 278.9 to 275.2 / 274.8 us alone, and to 272.0 /
// 270.0 us with the folded trunk below. So on.
inline constexpr EnvSwitch kConcatSplitSums{"STREHL_CONCAT_SPLIT_SUMS", true};

// the acting policy's deterministic action (the critical path): each trunk stage's bias and ReLU inside the next
// stage's im2col (ConvReluStack::forward_inference), two bias + ReLU passes fewer (2.5-2.8 us each under ncu, H200,
// forty-fifth session). The same bits (its GPU cases pass). On an H200 (forty-sixth session, twice) it takes the fp32
// path from 276.7 / 278.9 to 274.8 / 274.7 us alone, and gemm bf16 from 239.6 / 240.0 to 236.9 / 235.4 us. So on.
inline constexpr EnvSwitch kFoldedTrunkPasses{"STREHL_FOLDED_TRUNK", true};

// the acting policy's strict-fp32 3x3 layers at a small batch (trunk and heads) by the tiled kernel, bias and ReLU in its
// epilogue (nn/tiled_conv3x3.h), instead of im2col + a cuBLAS SIMT GEMM + split-K + the bias pass (22-25 us a 64 -> 64
// layer under ncu, H200, forty-fifth session) and the heads' tap convolutions. The same bits as its CPU twin (its GPU
// cases pass). On an H200 (forty-sixth session, twice, CUDA graph median) it takes the fp32 path from 270.7 / 269.4 to
// 248.2 / 247.1 us and gemm bf16 from 235.9 / 235.4 to 212.1 / 212.0 us; under ncu a 64 -> 64 layer takes 12.3-12.6 us,
// the policy 40 us instead of 82. So on.
inline constexpr EnvSwitch kTiledConv3x3{"STREHL_TILED_CONV3X3", true};

// the linear reconstruction's stream at the lowest scheduling priority and every other stream at the highest, the
// frame's CUDA graphs run by their nodes' priorities (engine/core/context.h): the block scheduler then gives the U-Net's
// kernels the SMs first and the linear product's blocks the room between them. Without it the two branches did not
// overlap: on an H100 timeline (forty-seventh session) the U-Net's first kernel started 26 us after the product's
// 24 us GEMV had ended, as the product's blocks had every SM. With it, the same: cuBLAS's blocks were all resident
// before the U-Net's first kernel came, and priorities only order blocks still waiting. The path took 263.7 / 263.6 us
// against 263.7 / 263.8 without (H100, twice); its cases pass. Off.
inline constexpr EnvSwitch kStreamPriorities{"STREHL_STREAM_PRIORITIES", false};


// the U-Net's innermost level in the fused forward on the GPU trimmed to its live taps (nn/live_taps.h): at the loop's
// input size its two layers read the 1 M weights that meet the image instead of 4.2 M each, three quarters of them
// multiplying the zero padding (11.4 and 10.5 us on an H100 timeline, forty-seventh session). The same nonzero
// products in another split, so not the same bits as the whole kernel; the fused and loop cases pass with it. On an
// H100 (forty-seventh session, twice, CUDA graph median) it takes the fp32 path from 263.7 / 263.8 to 254.3 / 254.0 us
// and gemm bf16 from 225.1 / 224.9 to 218.7 / 218.7 us. So on.
inline constexpr EnvSwitch kLiveTaps{"STREHL_LIVE_TAPS", true};

// im2col of a 4 x 4 kernel on the GPU (the U-Net's levels that store their columns: fp32's first three, bf16's six) by
// threads that load all 16 taps before they transform and store any (nn/im2col.cu), instead of the runtime-sized loop
// that waited for each load in turn: 4.9-7.0 us a level on an H100 timeline (forty-seventh session). The same values
// (nnStreamedGpu.Im2colGivesTheCpusValues). On an H100 (forty-seventh session, twice, CUDA graph median) it takes the
// fp32 path from 253.0 / 251.7 to 247.8 / 247.6 us and gemm bf16 from 218.1 / 218.0 to 212.2 / 212.0 us. So on.
inline constexpr EnvSwitch kIm2colFixedTaps{"STREHL_IM2COL_FIXED_TAPS", true};

// each context's cuBLAS handle given a 32 MiB workspace of its own (engine/core/context.cpp). Without one, cuBLAS
// allocates its split-K scratch stream-ordered, captured into the path's CUDA graph as memory nodes: the linear
// product's branch begins with one, and on an H100 timeline (forty-seventh session) the U-Net branch beside it started
// only after that branch had ended, 24-34 us in. With it the graph holds no memory nodes, but the U-Net branch still
// starts after the linear product has ended, and the path is the same: fp32 246.8 / 245.6 against 247.2 / 245.4 us,
// bf16 210.6 / 210.5 against 211.4 / 211.3 us (H100, twice). Its loop and SAC cases pass. Off.
inline constexpr EnvSwitch kCublasWorkspace{"STREHL_CUBLAS_WORKSPACE", false};

// the streamed product's split planned for the blocks of its kernel that one SM holds at once (the occupancy API), at
// most four, instead of four an SM: its 16-column kernels take 121 registers a thread, so an SM holds two of their
// 256-thread blocks, and down.3's and up.3's 512 blocks ran in two waves, each a whole latency chain (a split of K
// chunks fewer or as many as before: the same workspace bound). Another split, so other sums than with it off. On an
// H100 (forty-eighth session, twice, CUDA graph median) the fp32 path took 244.2 / 243.3 us with it against 248.0 /
// 246.8 without, and 241.6 / 240.6 with STREHL_STREAMED_PREFETCH too; every GPU case passes with both. So on.
inline constexpr EnvSwitch kStreamedOneWave{"STREHL_STREAMED_ONE_WAVE", true};

// the streamed product as a programmatic dependent launch (kernels/dependent_launch.h) whose blocks, once resident, ask
// L2 for their slice of the weights (cp.async.bulk.prefetch.L2) before they wait for the kernel before them: the weight
// stream starts while that kernel drains. Only a prefetch: the weights are read after the wait, so a kernel still
// writing them (an update, a copy) is seen, at worst as an L2 miss. On an H100 (forty-eighth session, twice) the fp32
// path took 244.9 / 244.1 us with it against 248.0 / 246.8 without, bf16 streamed 211.8 / 211.7 with both switches
// against 215.8 / 215.6 (gemm bf16: 211.2 / 211.0). So on.
inline constexpr EnvSwitch kStreamedPrefetch{"STREHL_STREAMED_PREFETCH", true};

// the streamed product's x chunk staged with its loads issued ahead of their stores (nn/streamed_gemm.cu): a stored
// operand as float4 loads, four a thread in flight; an im2col operand fetched eight values at a time before their
// transforms. The runtime-sized loop waited for each value in turn: up.3 stages 32 a thread (16 us on an H100 timeline,
// forty-eighth session), down.3 16 through the BatchNorm's division and square root. The same values in the same places
// (nnStreamedGpu.GatheredOperandGivesTheStoredOperandsBits with it: the two staging forms give the same bits). On an
// H100 (forty-eighth session, twice, CUDA graph median) the fp32 path took 236.6 / 235.5 us with it against 243.5 /
// 242.1 without; every GPU case passes with it. So on. (Products of up to 256 columns in groups of 16 blocks, for the
// shallow levels, were slower with it or without: fp32 238.4 / 236.8 and 250.8 / 249.4 us, bf16 streamed 215 -> 229 us.
// Removed.)
inline constexpr EnvSwitch kStreamedStageAhead{"STREHL_STREAMED_STAGE_AHEAD", true};

// the linear reconstruction's product (the 52 MB command matrix, 24 us alone on an H100) begun on its stream at the
// point its correction source names (CorrectionSource::correction's midway), not at the fork. The U-Net names the end
// of its deep levels (after up.3) in bf16 and the fork in fp32 (UNetReconstructor): beside the deep levels the product
// slowed their weight streams (the removed STREHL_UNET_FIRST); the levels after them stream little. On an H100
// (forty-eighth session, twice, CUDA graph median) bf16 (gemm) took 208.2 / 208.2 us after up.3 against 211.1 / 210.9 at the fork,
// but fp32 (streamed) 255.9 / 254.5 against 236.4 / 235.3: there the product, beside up.2's and up.1's cuBLAS GEMMs,
// slowed them more than it gained. With the switch off the product begins at the fork whatever the source says.
inline constexpr EnvSwitch kLinearMidway{"STREHL_LINEAR_MIDWAY", true};

// every for_each kernel (the element passes: split sums, concats, im2col, col2im, the loop's small kernels) as a
// programmatic dependent launch, the others as STREHL_PDL says: each may be scheduled while the kernel before it drains
// and then waits for it. STREHL_PDL makes every kernel of ours dependent; with the tiled policy kernel that was slower
// (forty-sixth session), and the streamed product is dependent on its own (STREHL_STREAMED_PREFETCH). Each waits before
// its first memory access (dependent_kernel_prologue), so the order of reads and writes is that of plain launches. On an
// H100 (forty-eighth session, twice, CUDA graph median) fp32 took 254.3 / 253.2 us with it against 255.9 / 254.5, bf16
// (gemm) 207.9 / 207.9 against 208.2 / 208.2; on an H200 fp32 222.4 / 223.2 against 223.8 / 224.4, bf16 (streamed)
// 192.2 / 192.4 against 195.8 / 196.5; the streamed, loop and SAC cases pass with it (STREHL_PDL=1, which includes it,
// passed every GPU case in the forty-sixth session). So on.
inline constexpr EnvSwitch kDependentElementwise{"STREHL_PDL_ELEMENTWISE", true};

// the tiled 3x3 kernel stages its patch and weights by 16-byte asynchronous copies where the rows are 16-byte aligned
// (the policy's 40-pixel rows and its 64 x 9 weights a channel), 10 + 4.5 copies a thread on a 64 -> 64 layer instead
// of 48 four-byte ones; the weights then move to the [c][ky][kx][k] layout the sums read in shared memory. Under ncu the
// kernel's time grew with its copies a thread (4.9 us at 7.5 copies, 12.3 at 48; the 64 -> 1 head, 144 products a
// thread, 7.3 us at 32). The same sums: the kernel's GPU cases check it against its CPU twin bit for bit. On an H200
// (forty-ninth session, twice, CUDA graph median) fp32 took 210.8 / 210.4 us with it against 215.7 / 214.6, bf16 171.6 /
// 171.2 against 177.0 / 177.5; every GPU case passes with it, the tiled, SAC and loop cases without. So on.
inline constexpr EnvSwitch kTiledWideCopies{"STREHL_TILED_WIDE_COPIES", true};

// the tiled 3x3 kernel (the acting policy's four layers) as a programmatic dependent launch whose blocks ask L2 for
// their weights before they wait for the kernel ahead (nn/tiled_conv3x3.cu), where it was a plain launch: each layer's
// launch and ramp then overlap the layer before. (Dependent launches of every kernel of ours, STREHL_PDL, cost the path
// 6-12 us beside the tiled kernel in the forty-sixth session.) On an H200 (fifty-second session, twice, CUDA graph
// median) fp32 took 205.3 / 205.0 us with it against 206.9 / 207.3, bf16 168.2 / 168.1 against 174.3 / 172.6; its
// tiled, SAC and loop cases pass with it. So on.
inline constexpr EnvSwitch kTiledDependent{"STREHL_TILED_PDL", true};
// the tiled 3x3 kernel asks for the most shared memory an SM has (its carveout preference at 100%), so that two of its
// blocks fit an SM whatever carveout the driver would choose (200 blocks on a trunk layer). On the same H200, alone:
// fp32 203.7 / 204.6 us against 206.4 / 208.1, bf16 174.4 / 174.0 against 173.8 / 173.8; with the dependent launch, fp32
// 205.4 / 204.7 against 205.9 / 205.6 (that alone) and 207.5 / 207.3 (neither), bf16 168.4 / 167.1 against 167.7 / 169.1
// and 173.8 / 173.4. So on.
inline constexpr EnvSwitch kTiledMaxShared{"STREHL_TILED_MAX_SHARED", true};

// row-major matrix-vector products of a few columns (the loop's action maps and modal filter, 1258 x 1256 and 1258 x
// 1258: about 6 us each as cuBLAS gemv on an H200 timeline, forty-eighth session) by kernels/row_major_gemv.h, a warp a
// row, its rows asked of L2 before it waits for the kernel ahead (a programmatic dependent launch). On an H200
// (forty-ninth session, twice) fp32 took 210.8 / 210.4 us with it against 215.9 / 216.1 (cuBLAS), bf16 171.6 / 171.2
// against 177.3 / 177.2; every GPU case passes with it, the SAC and loop cases without. So on.
inline constexpr EnvSwitch kRowMajorGemv{"STREHL_ROW_MAJOR_GEMV", true};

// row-major products of a few columns whose rows hold kLongRowGemvLength values or more (the command matrix, stored
// row-major on the GPU for it: 1258 x 10.3k, 52 MB in fp32) by the long-row kernel of kernels/row_major_gemv.h, a block
// of four rows with every thread's loads in flight, instead of cuBLAS's column-major gemv and its split-K reduce (19.1
// + 2.2 us on an H200 timeline, forty-ninth session). Slower in the fp32 path on an H200 (fiftieth session, CUDA graph
// median, twice): 224.5 / 224.9 us against 210.0 / 211.1 with cuBLAS's at the fork, and 223.0 / 222.1 against 218.3 /
// 219.0 with the product and the U-Net on one stream (STREHL_FORKED_RECON=0); as a plain launch or with twice the loads
// in flight 217.9-221.8 against 210.8 / 212.0. Under ncu (caches flushed) it reads the 52 MB in 22.3 us (2.35 TB/s, 49%
// of the DRAM's peak), about cuBLAS's time. So off; the bf16 command matrix (control.linear_math: bf16) takes the
// long-row kernel whatever this says.
inline constexpr EnvSwitch kLongRowGemv{"STREHL_LONG_ROW_GEMV", false};

// the U-Net's fp32 first down level at batch 1 (at most 16 input channels: down.0, 4 -> 64) by the tiled down kernel
// (nn/tiled_down_conv.h: the input's transform, the convolution and its sums in one kernel, the weights laid out for it by
// Conv2d::prepare_inference) instead of im2col + a cuBLAS SIMT GEMM (2.7 + 4.2 us on an H200 timeline; the kernel 3.3 us,
// fifty-first session). Other sums than the GEMM's (the CPU twin gives the kernel's bits). Taking down.1 and down.2 too it
// made the fp32 path 6-9 us slower (first form: 20 us); down.0 alone 1 us slower (H200, fifty-second session: 208.0-208.2
// against 206.2-207.3 us, three times). Off; kept as the base of a form that splits the input channels over more blocks.
inline constexpr EnvSwitch kTiledDownConv{"STREHL_TILED_DOWN_CONV", false};

// the streamed product's gathered im2col (the U-Net's deep convolutions in fp32) staged a thread a channel's taps of a
// column (nn/streamed_gemm.cu, Im2colOperand::channel_taps): the index divisions and the BatchNorm's constants and square
// root once for 16 values (4 for the innermost level's live 2 x 2), where each value paid them; down.3 and down.4
// issued 7.5-9 instructions per multiply-add (ncu, H200, fifty-second session). The same values in the same places (its
// streamed, U-Net and loop cases pass with it). On an H200 (fifty-third session, twice, CUDA graph median) the fp32 path
// took 194.8 / 194.9 us with it, 197.6 / 198.6 by the previous build; on another H200, with the build's other changes
// mended, 200.5 / 200.0 against 200.6 / 202.3 (the bf16 mode, which stores its columns, does not use it). So on.
inline constexpr EnvSwitch kStreamedTapStaging{"STREHL_STREAMED_TAP_STAGING", true};

// the linear reconstruction's product (the command matrix: 52 MB in fp32, 26 in bf16) on at most this many blocks of the
// long-row kernel (kernels/row_major_gemv.h), each taking its row groups in turn, begun at the fork whatever the U-Net's
// midway says, so that it streams the matrix beside the whole U-Net on part of the card instead of taking every SM
// before it (fp32: cuBLAS's gemv) or beside its shallow up levels (bf16). Each row's sum is the long-row kernel's,
// whatever the blocks. 0: cuBLAS (fp32) or the whole-grid long-row kernel (bf16) where the midway says. Unset
// (kLinearBlocksUnset): kNarrowFp32LinearBlocks for the fp32 matrix, 0 for the bf16 one. On an H200 (fifty-third session,
// twice each, CUDA graph median) the fp32 path took 200.5 / 200.0 us at 0, 206.3 at 16, 201.2 / 201.6 at 24, 198.5 / 198.7
// at 32, 195.7 / 195.7 at 48; on the same card 199.9 / 199.5 at 0, 196.4 / 195.1 at 48, 196.3 / 195.0 at 64, 206 at 96 and
// 216 at 132 (too few blocks: the U-Net waits for the product; too many: the product slows the U-Net's kernels). Without
// the linear term the path is 199 us: at 48 blocks the product costs nothing more. The bf16 mode took 154.3 / 153.9 us
// at 0 and 157.7-160.8 at 16 to 48: there the whole-grid product after up.3 stays.
inline constexpr int kLinearBlocksUnset = -1, kNarrowFp32LinearBlocks = 48;
inline constexpr EnvCount kLinearBlocks{"STREHL_LINEAR_BLOCKS", kLinearBlocksUnset, 1 << 16};

inline bool env_switch(const EnvSwitch& s) {
  const char* v = std::getenv(s.variable);
  if (v && std::string(v) == "0") return false;
  if (v && std::string(v) == "1") return true;
  return s.by_default;
}

inline int env_count(const EnvCount& c) {
  const char* v = std::getenv(c.variable);
  if (!v || !*v) return c.by_default;
  char* end = nullptr;
  const long n = std::strtol(v, &end, 10);
  STREHL_REQUIRE(*end == '\0' && n >= 0 && n <= c.at_most, "environment variable ", c.variable, "='", v,
                 "': a whole number from 0 to ", c.at_most, " is allowed");
  return int(n);
}

// "STREHL_FUSED_RELU=1 STREHL_TAP_KERNELS=0 ... STREHL_LINEAR_BLOCKS=0": the state of every switch and count in this
// process.
inline std::string describe_env_switches() {
  std::string out;
  for (const EnvSwitch& s : {kFusedReluPasses, kTapKernels, kDirectConvolution, kSacUpdateGraph,
                            kTf32Heads, kDependentLaunch, kImplicitConvolution, kThinConvolution, kForkedReconstruction, kTunedGemm,
                             kImplicitTensorCores, kTensorOneBlockAnSm, kStreamedOneKernel,
                             kStreamedGatherIm2col, kStreamedGatherConcat, kConcatCol2im, kConcatSplitSums,
                             kFoldedTrunkPasses, kTiledConv3x3, kStreamPriorities, kLiveTaps,
                             kIm2colFixedTaps, kCublasWorkspace, kStreamedOneWave, kStreamedPrefetch,
                             kStreamedStageAhead, kLinearMidway, kDependentElementwise, kTiledWideCopies, kRowMajorGemv,
                             kLongRowGemv, kTiledDownConv, kTiledDependent, kTiledMaxShared, kStreamedTapStaging})
    out += (out.empty() ? "" : " ") + std::string(s.variable) + (env_switch(s) ? "=1" : "=0");
  for (const EnvCount& c : {kLinearBlocks}) {
    const int n = env_count(c);
    out += " " + std::string(c.variable) + "=" + (n < 0 ? std::string("unset") : std::to_string(n));
  }
  return out;
}

}  // namespace strehl
