#include "engine/core/fftw_planner.h"

#include <fftw3.h>
#include <omp.h>

namespace strehl {

std::unique_lock<std::mutex> lock_fftw_planner() {
  static std::mutex m;
  std::unique_lock<std::mutex> lock(m);
  static const bool threads_ready = (fftwf_init_threads() != 0);  // once, under the lock
  static const bool planner_safe = (fftwf_make_planner_thread_safe(), true);
  (void)planner_safe;
  if (threads_ready) fftwf_plan_with_nthreads(omp_get_max_threads());
  return lock;
}

}  // namespace strehl
