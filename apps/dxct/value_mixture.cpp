#include "apps/dxct/value_mixture.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <opencv2/core.hpp>
#include <opencv2/ml.hpp>

namespace dxct::apps {

ValueMixture fit_value_mixture(const std::vector<float>& values, int k) {
  if (k < 1) throw std::invalid_argument("a mixture needs at least 1 component, asked for " + std::to_string(k));
  if (values.size() < static_cast<size_t>(10 * k)) {
    throw std::invalid_argument("too few values (" + std::to_string(values.size()) + ") for " +
                                std::to_string(k) + " components");
  }
  cv::Mat samples(static_cast<int>(values.size()), 1, CV_64F);
  for (size_t i = 0; i < values.size(); ++i) samples.at<double>(static_cast<int>(i)) = values[i];
  auto em = cv::ml::EM::create();
  em->setClustersNumber(k);
  em->setCovarianceMatrixType(cv::ml::EM::COV_MAT_DIAGONAL);
  em->setTermCriteria(cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 100, 1e-7));
  cv::Mat log_likelihoods;
  if (!em->trainEM(samples, log_likelihoods, cv::noArray(), cv::noArray())) {
    throw std::runtime_error("EM did not converge for " + std::to_string(k) + " components");
  }
  ValueMixture out;
  const cv::Mat means = em->getMeans(), weights = em->getWeights();
  std::vector<cv::Mat> covs;
  em->getCovs(covs);
  for (int c = 0; c < k; ++c) {
    out.components.push_back({means.at<double>(c, 0), std::sqrt(covs[c].at<double>(0, 0)), weights.at<double>(0, c)});
  }
  std::sort(out.components.begin(), out.components.end(),
            [](const MixtureComponent& a, const MixtureComponent& b) { return a.mean < b.mean; });
  out.log_likelihood = cv::sum(log_likelihoods)[0];
  out.bic = -2.0 * out.log_likelihood + (3.0 * k - 1.0) * std::log(static_cast<double>(values.size()));
  return out;
}

}  // namespace dxct::apps
