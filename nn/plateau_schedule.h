// The learning-rate and stopping rules of the U-Net training: PyTorch's ReduceLROnPlateau (mode min,
// threshold 1e-4 relative: the rate is multiplied by `factor` once more than `patience` epochs have
// passed without a new best) and early stopping after `early_stop` epochs without a new best loss.
#pragma once
#include <cmath>

namespace strehl::nn {

class PlateauSchedule {
 public:
  PlateauSchedule(double learning_rate, double factor, int patience, int early_stop)
      : rate_(learning_rate), factor_(factor), patience_(patience), early_stop_(early_stop) {}

  // Records one epoch's eval loss; returns true when it is the best so far (strictly lower).
  bool record(double loss) {
    const bool best = loss < best_;
    if (best) {
      best_ = loss;
      since_best_ = 0;
    } else {
      ++since_best_;
    }
    if (loss < plateau_best_ * (1 - 1e-4)) {
      plateau_best_ = loss;
      bad_epochs_ = 0;
    } else if (++bad_epochs_ > patience_) {
      rate_ *= factor_;
      bad_epochs_ = 0;
    }
    return best;
  }
  double learning_rate() const { return rate_; }
  double best() const { return best_; }
  bool should_stop() const { return since_best_ >= early_stop_; }

 private:
  double rate_, factor_;
  int patience_, early_stop_;
  double best_ = INFINITY, plateau_best_ = INFINITY;
  int bad_epochs_ = 0, since_best_ = 0;
};

}  // namespace strehl::nn
