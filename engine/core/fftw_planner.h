#pragma once

// One lock for every FFTW planner call of the engine (Fft1d and Fft2d, plans and their destruction):
// FFTW's planner is process-wide state and not thread-safe. The first lock also starts FFTW's
// threads and asks FFTW to serialise planner calls made elsewhere (3.3.5+).

#include <mutex>

namespace strehl {

// Holds the planner lock; plans made under it use omp_get_max_threads() threads.
std::unique_lock<std::mutex> lock_fftw_planner();

}  // namespace strehl
