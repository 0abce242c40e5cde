#include "pipeline/view_preprocessor.h"

#include <stdexcept>

namespace dxct::pipeline {

ViewPreprocessor::ViewPreprocessor(std::string data_kind, int64_t rows, int64_t cols,
                                   preprocessing::CorrectionOptions options,
                                   preprocessing::DetectorWindow window)
    : data_kind_(std::move(data_kind)), rows_(rows), cols_(cols), options_(options), window_(window) {
  preprocessing::windowed_size(window_, rows_, cols_);  // throws when it does not fit
  if (data_kind_ != "log" && data_kind_ != "intensity") {
    throw std::invalid_argument("data kind must be log or intensity, not '" + data_kind_ + "'");
  }
}

void ViewPreprocessor::set_window(preprocessing::DetectorWindow window) {
  if (prepared_any_) throw std::logic_error("the detector window changes only before the first projection");
  preprocessing::windowed_size(window, rows_, cols_);  // throws when it does not fit
  window_ = window;
}

void ViewPreprocessor::add_to(std::map<int64_t, cv::Mat>& frames, const StoredFrame& frame) {
  frames[frame.index] = frame.pixels;
}

std::vector<float> ViewPreprocessor::average(const std::map<int64_t, cv::Mat>& frames) const {
  std::vector<float> mean;
  cv::Mat sum, largest;
  for (const auto& [index, pixels] : frames) {
    cv::Mat f;
    pixels.convertTo(f, CV_64F);
    if (sum.empty()) {
      sum = f;
      largest = f.clone();
    } else {
      sum += f;
      largest = cv::max(largest, f);
    }
  }
  if (sum.empty()) return mean;
  sum = sum.reshape(1, 1);
  largest = largest.reshape(1, 1);
  mean.resize(sum.total());
  const double* s = sum.ptr<double>();
  const double* l = largest.ptr<double>();
  for (size_t k = 0; k < mean.size(); ++k) {
    mean[k] = preprocessing::reference_mean_pixel(s[k], l[k], static_cast<double>(frames.size()),
                                                  options_.saturation_counts);
  }
  return mean;
}

bool ViewPreprocessor::calibrated() const {
  return data_kind_ == "log" || (!dark_mean_.empty() && !flat_mean_.empty());
}

PreparedView ViewPreprocessor::prepare(const StoredFrame& frame) {
  PreparedView v;
  v.index = frame.index;
  v.vector = frame.vector;
  v.stored = frame.stored;
  const size_t n = static_cast<size_t>(rows_ * cols_);
  if (frame.pixels.rows != rows_ || frame.pixels.cols != cols_) {
    throw std::invalid_argument("projection " + std::to_string(frame.index) + " is " +
                                std::to_string(frame.pixels.rows) + " x " +
                                std::to_string(frame.pixels.cols) + ", the detector " +
                                std::to_string(rows_) + " x " + std::to_string(cols_));
  }
  prepared_any_ = true;
  frame.pixels.convertTo(counts_, CV_32F);  // continuous: convertTo allocates it whole
  const bool windowed = !window_.is_identity();
  std::vector<float>& tau = windowed ? full_tau_ : v.tau;
  std::vector<float>& weights = windowed ? full_weights_ : v.weights;
  tau.resize(n);
  weights.resize(n);
  if (data_kind_ == "log") {
    v.invalid = preprocessing::mask_log(counts_.ptr<float>(), n, tau.data(), weights.data(), options_);
  } else {
    v.invalid = preprocessing::correct_intensity(counts_.ptr<float>(), dark_mean_.data(), flat_mean_.data(),
                                                 n, tau.data(), weights.data(), options_);
  }
  if (windowed) {
    preprocessing::apply_window(window_, rows_, cols_, tau, weights, v.tau, v.weights);
    v.vector = preprocessing::windowed_vector(window_, rows_, cols_, v.vector);
  }
  return v;
}

std::vector<PreparedView> ViewPreprocessor::take(const StoredFrame& frame) {
  std::vector<PreparedView> ready;
  switch (frame.kind) {
    case StoredKind::dark:
      add_to(darks_, frame);
      dark_mean_ = average(darks_);
      break;
    case StoredKind::flat:
      add_to(flats_, frame);
      flat_mean_ = average(flats_);
      break;
    case StoredKind::projection:
      waiting_.push_back(frame);
      break;
  }
  if (frame.kind != StoredKind::projection && !dark_mean_.empty() && !flat_mean_.empty()) {
    options_.min_open_beam = preprocessing::open_beam_floor(dark_mean_.data(), flat_mean_.data(), flat_mean_.size());
  }
  if (!calibrated()) return ready;
  for (const auto& f : waiting_) ready.push_back(prepare(f));
  waiting_.clear();
  return ready;
}

}  // namespace dxct::pipeline
