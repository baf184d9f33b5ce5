// RAII cuDNN descriptors shared by the layers' GPU paths. Only included by code built with
// STREHL_WITH_CUDNN; nothing here is visible to the CPU build.
#pragma once
#ifdef STREHL_WITH_CUDNN
#include "engine/core/cuda_check.h"
#include "nn/tensor.h"

namespace strehl::nn {

inline cudnnHandle_t cudnn(const Context& ctx) { return static_cast<cudnnHandle_t>(ctx.cudnn_handle()); }

class TensorDescriptor {
 public:
  TensorDescriptor() { STREHL_CUDNN_CHECK(cudnnCreateTensorDescriptor(&handle_)); }
  explicit TensorDescriptor(Dims d) : TensorDescriptor() { set(d); }
  ~TensorDescriptor() { cudnnDestroyTensorDescriptor(handle_); }
  TensorDescriptor(const TensorDescriptor&) = delete;
  TensorDescriptor& operator=(const TensorDescriptor&) = delete;
  void set(Dims d, bool nhwc = false, cudnnDataType_t type = CUDNN_DATA_FLOAT) {
    STREHL_CUDNN_CHECK(cudnnSetTensor4dDescriptor(handle_, nhwc ? CUDNN_TENSOR_NHWC : CUDNN_TENSOR_NCHW, type, d.n,
                                                  d.c, d.h, d.w));
  }
  cudnnTensorDescriptor_t get() const { return handle_; }

 private:
  cudnnTensorDescriptor_t handle_;
};

}  // namespace strehl::nn
#endif
