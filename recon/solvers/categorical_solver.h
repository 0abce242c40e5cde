// The categorical method (paper sections 3.1-3.8, DESIGN.md section 3).
//
// Objective: per voxel i a distribution theta_i on the simplex over the m
// known materials mu_k (1/mm). With e = A mu_hat - tau (optical depth) and
// the surrogate values mu_hat (expectation sum_k theta_ik mu_k by default),
// the ideal gradient (Eq. 9) g_ik = sum_r w_r (e_r + d_ik A_ri)^2,
// d_ik = mu_k - mu_hat_i, is, after the modified natural gradient (Eq. 12)
// removes the part that does not depend on k:
//   g^_ik = s [ 2 b_i (d_ik - dbar_i) + c_i (d_ik^2 - v_i) ]
//   b = A^T (w o e), c = (A o A)^T w, dbar_i = sum_l theta_il d_il,
//   v_i = sum_l theta_il d_il^2,
// one forward and one back projection per step (c is computed once).
//
// Normalization (so one TV weight serves every scene size): the data term is
// divided by s^-1 = mean_i(c_i) * (mu_max - mu_min)^2, i.e. by the cost of
// changing one average voxel across the whole attenuation range. The total
// objective is s sum_r w_r e_r^2 + f tv_weight TV(Theta), f =
// tv_dimension_factor (1 in 2D, 0.2 in 3D, measured), so one tv_weight serves
// 2D and 3D (total_variation.h); after the TVR-DART start the weight is
// further multiplied by init_tvr_dart_tv_factor (init_tvr_dart_tv_factor_3d
// in 3D). Optionally (off by default,
// tv_reference_rays_per_voxel) also by tv_ray_factor, reference / rays per
// voxel: the data term's weight then grows with the data, as a likelihood's
// does (3D factor 0.4 with it).
//
// Offsets (paper section 4.3, off by default; OffsetOptions): per voxel and
// material an attenuation offset delta_ik (1/mm), so that material k at voxel
// i has mu_k + delta_ik; the surrogate values and the ideal gradient use these
// per-voxel candidates (d_ik = mu_k + delta_ik - mu_hat_i), and the objective
// gains the Gaussian prior weight sum_ik delta_ik^2 / (2 sigma_k^2). delta is
// optimized jointly with Theta (see OffsetOptions for its gradient).
//
// Inputs: Problem (projector, tau, weights, mu). Output: Theta [N, m] and
// uint8 labels argmax_k theta_ik. Tests: test_categorical_solver.cpp (the
// fast gradient against a literal Listing-1 implementation),
// test_categorical_offsets.cpp (the offsets).
#pragma once

#include <cmath>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <ATen/Tensor.h>

#include "recon/solvers/problem.h"
#include "recon/solvers/tvr_dart_solver.h"

namespace torch::optim {
class Optimizer;
}

namespace dxct::recon {

enum class Surrogate { expectation, mode, sample };
// How Theta stays on the simplex (section 3.6): modified natural gradient
// g - <g, theta> (default), projected natural gradient theta o (g - <g,
// theta>), projected gradient descent on the raw gradient, each followed by
// the Euclidean projection; or softmax logits (theta = softmax(l), no
// projection).
enum class SimplexMethod { modified_natural, natural, projected, softmax };
// Ideal gradient (Eq. 9, default) or the surrogate objective's full gradient
// with its coupling terms (Eq. 8). For the expectation surrogate
//   J = sum_r w_r e_r^2 + (1/N) sum_i c_i var_i,  var_i = sum_k theta_ik mu_k^2 - mu_hat_i^2,
//   N dJ/dtheta_jl = 2 N b_j mu_l + c_j (mu_l^2 - 2 mu_hat_j mu_l)
// (tests check it against autograd through the projector); for mode and
// sample the coupling vanishes and it equals the ideal gradient.
enum class GradientKind { ideal, surrogate };
enum class OptimizerKind { adam, sgd, momentum };
// The start: a soft assignment from SIRT (init_sirt_iterations), uniform,
// or from TVR-DART's soft segmentation (init_tvr_dart_iterations L-BFGS
// iterations); automatic = tvr_dart for limited-angle data, 2D and 3D (the
// largest gap between the views' in-plane directions, modulo 180 degrees,
// above kLimitedAngleGapRad), sirt otherwise: from the SIRT start the method
// stops in a local minimum in limited angle (in 3D too, where the TVR-DART
// start makes a run about 4x slower), while on full-angle real data (the
// gel phantom) the TVR-DART start does worse (docs/method.md,
// "Initialization").
enum class InitKind { sirt, uniform, tvr_dart, automatic };
constexpr double kLimitedAngleGapRad = 40.0 * M_PI / 180.0;
// The data term's normalization s = 1 / (mean_i c_i * gap^2): gap = the
// attenuation range (range) or the smallest gap between two materials (gap,
// the cost of one voxel changing to its nearest other material, so that one
// TV weight means the same whatever the number of materials).
enum class DataNormalization { range, gap };

// Parsers name the allowed values in their error messages.
Surrogate parse_surrogate(const std::string& name);
SimplexMethod parse_simplex_method(const std::string& name);
OptimizerKind parse_optimizer(const std::string& name);
InitKind parse_init(const std::string& name);
DataNormalization parse_normalization(const std::string& name);
std::string to_string(DataNormalization value);
// The factor on tv_weight for a volume: 1 in 2D; in 3D 0.2, or 0.4 with the
// rays-per-voxel scaling (`ray_scaled`). Measured with the defaults
// (tv_weight 0.05, 2000 iterations): on 128^2 2D phantoms the accuracy peaks
// at 0.05 and falls steeply below it (20 views: 99.9% at 0.05, 80-86% at
// 0.02-0.03), while on 48^3 phantoms (cone beam 12 and 24 views, parallel 12
// views, seeds 1-4) it peaks at 0.015 of the same normalized scale (12 cone
// views: mean 99.3% at 0.015, 98.8% at 0.05; seed 3: 97.6% vs 95.7%); 0.2
// gives a mean of 99.3%. With the scaling (reference 0.25, tv_weight 0.04),
// 12 cone views, seeds 1-4: mean 98.7 / 99.3 / 99.2% at 0.3 / 0.4 / 0.5
// (24 views: 100%).
double tv_dimension_factor(const VolumeGeometry& volume, bool ray_scaled = false);
// reference / rho with rho = (rays with w > 0 that cross the volume) / voxels;
// 1 when reference is 0 (the scaling off). One forward projection.
double tv_ray_factor(const Projector& projector, const at::Tensor& weights, double reference);

// The gap of the normalization (1/mm).
double normalization_gap(const std::vector<double>& mu_per_mm, DataNormalization normalization);
GradientKind parse_gradient(const std::string& name);
std::string to_string(GradientKind value);
std::string to_string(Surrogate value);
std::string to_string(SimplexMethod value);
std::string to_string(OptimizerKind value);
std::string to_string(InitKind value);

// Per-voxel per-material offsets delta_ik (section 4.3). The delta gradient is
// the exact gradient of the surrogate's data term plus the prior:
//   dL/ddelta_ik = 2 s b_i dmu_hat_i/ddelta_ik + weight delta_ik / sigma_k^2,
// dmu_hat_i/ddelta_ik = theta_ik (expectation), [k = k_i] (mode: the argmax;
// sample: the drawn material, an unbiased estimate of the expectation's),
// b = A^T (w o e) as in the Theta gradient. It is optimized on z = delta /
// sigma_k (dimensionless, so learning_rate is a step in units of sigma_k) with
// the Theta optimizer's kind and formulas and its own moments. Supported with
// gradient "ideal" and simplex "modified-natural" or "natural" (the fused
// update); other combinations are refused by validate().
struct OffsetOptions {
  bool enabled = false;
  double weight = 0.1;  // lambda_delta (the paper's), relative to the normalized data term
  // sigma_k (1/mm): one value for every material or one per material; empty:
  // sigma_fraction times the smallest gap between two materials.
  std::vector<double> sigma_per_mm;
  double sigma_fraction = 0.5;
  double learning_rate = 2e-2;  // in units of sigma_k per step
  // sigma_k for the given materials; throws when the count does not fit.
  std::vector<double> sigmas(const std::vector<double>& mu_per_mm) const;
};

constexpr int kStableLabelCheckSteps = 10;
// A voxel is confident when its label's probability exceeds this, and a run
// has converged when at least kConvergedFraction of its voxels are
// (CategoricalResult::confident_fraction; the live rounds' too).
constexpr double kConfidentProbability = 0.99;
constexpr double kConvergedFraction = 0.9;
// With per-voxel offsets a run has settled only once no offset has moved by
// more than this fraction of its material's sigma within the window either.
constexpr double kStableOffsetFraction = 0.01;

struct CategoricalOptions {
  Surrogate surrogate = Surrogate::expectation;
  GradientKind gradient = GradientKind::ideal;
  SimplexMethod simplex = SimplexMethod::modified_natural;
  OptimizerKind optimizer = OptimizerKind::adam;
  double learning_rate = 2e-2;
  double momentum = 0.9;   // sgd with momentum
  int iterations = 2000;
  // The run ends early once no voxel's label (argmax_k theta_ik) has changed
  // for this many steps, checked every kStableLabelCheckSteps steps (with
  // offsets on, nor any offset by more than kStableOffsetFraction sigma); 0
  // runs every iteration. With 500, the bench's quick plan on seeds 101-103 (Fig.
  // 7, 96^2 and 24^3, tuned.json) gives every run's accuracy as 2000 steps
  // did but one voxel of one run, and 27 of the 48 runs stop early, with 26%
  // fewer steps in all (docs/method.md, "Stopping").
  int stable_label_steps = 500;
  // The run's start (SIRT or TVR-DART, not a set_theta warm start) is kept
  // when its labels fit the objective the method minimizes,
  //   J(l) = s sum_r w_r (A mu(l) - tau)_r^2 + tv_weight * TV(onehot(l)),
  // better than the final labels do: a relaxed run can end with a Theta
  // whose relaxed loss is lower but whose labels fit worse. That happened
  // where the noise is strong (session 25, bench 256^2 poisson, 20 views,
  // seed 101: J 265.3 for TVR-DART's labels, 268.7 for the final ones);
  // docs/method.md, "Keeping the start", lists the bench runs that keep it.
  bool keep_better_start = true;
  // A run that ends with fewer than kConvergedFraction of its voxels
  // confident (max_k theta_ik > 0.99) runs again from its start with the TV
  // weight times tv_backoff_factor, at most tv_backoffs times (0: never),
  // and its labels are kept where they fit J at the run's own TV weight
  // better than the earlier run's (the J of keep_better_start).
  // Where the data are noisy a prior strong enough for few clean views holds
  // the relaxation inside the simplex (256^2 poisson, TV weight 0.094: 0-45%
  // of the voxels confident), and the labels of such a run are neither a
  // vertex nor a fit; a weaker prior lets it reach one. Clean runs converge
  // and are not run again. docs/method.md, "TV back-off".
  int tv_backoffs = 0;
  double tv_backoff_factor = 0.125;
  double tv_weight = 0.05;  // relative to the normalized data term
  double tv_epsilon = 1e-3;
  InitKind init = InitKind::sirt;
  int init_sirt_iterations = 50;
  int init_tvr_dart_iterations = 1000;  // L-BFGS iterations of the tvr-dart start
  // The tvr-dart start's other options (sharpness, TV weight, ...); its
  // iterations are init_tvr_dart_iterations. A config's "tvr_dart" section
  // sets them (categorical_options, apps/dxct/recon_config.h), so the start
  // is the baseline run.
  TvrDartOptions init_tvr_dart;
  // tv_weight is multiplied by this when the run starts from TVR-DART: from
  // the SIRT start the TV term must also pull the solution out of SIRT's
  // streaks, which the TVR-DART start has already done, and a weaker prior
  // then fits the data better (45 views over 120 / 90 degrees, seeds 1-4:
  // 99.91 / 97.28% at 0.4, 98.95 / 96.86% at 1; docs/method.md, "Initialization").
  double init_tvr_dart_tv_factor = 0.4;
  // The same factor for 3D volumes (on top of tv_dimension_factor): bench
  // 24^3 cone beam, 7 materials, 90 and 120 degrees, 12 and 24 views,
  // tuning seeds 1-4: mean 96.31 / 97.19 / 96.96% at 0.4 / 0.7 / 1.
  double init_tvr_dart_tv_factor_3d = 0.7;
  // When > 0, tv_weight is the weight of a scene with this many measured rays
  // per voxel, and a scene with rho rays per voxel uses tv_weight * reference
  // / rho (tv_ray_factor): more data per unknown, a weaker prior, which keeps
  // thin features that a fixed weight erases at many views. Off (0) by
  // default: on a 48^2 three-material scene with 24 views (rho 0.75) the weak
  // prior leaves the solver in a local minimum (90.1% against 100% at a
  // fixed 0.05). configs/tuned_ray_scaled.json turns it on (docs/method.md,
  // "Rays-per-voxel TV scaling").
  double tv_reference_rays_per_voxel = 0.0;
  DataNormalization normalization = DataNormalization::range;
  uint64_t seed = 0;  // sample surrogate
  OffsetOptions offsets;
  void validate() const;  // throws std::invalid_argument
};

// The factor on the TV weight after the TVR-DART start for this volume:
// init_tvr_dart_tv_factor, or init_tvr_dart_tv_factor_3d when the volume has
// three axes.
double tvr_dart_start_tv_factor(const CategoricalOptions& options, const VolumeGeometry& volume);

// The options for a run on the scan's grid refined by `refinement` alone,
// from its own start (recon/geometry/label_grid.h; the HTC2022 scene's
// recon.grid_refinement — dxct reconstruct --refine runs coarse to fine,
// recon/solvers/grid_refinement.h), scan_volume the unrefined grid: the TV
// weight times the refinement (measured on fan30fine, docs/method.md,
// "Grid refinement", tuning seeds 2-4, refined-grid weight 0.05 / 0.1 / 0.2 with the
// default 0.05: 89.8 / 99.8 / 97.5% mean), and rays per voxel counted on the
// scan's grid, not the refined one.
CategoricalOptions refined_grid_options(CategoricalOptions options, int refinement, const VolumeGeometry& scan_volume);

struct CategoricalStep {
  double data_loss = 0.0;  // s sum w e^2 (normalized)
  double tv = 0.0;         // TV(Theta)
  double residual = 0.0;   // sum_r w_r e_r^2 (optical depth^2)
  double offset_prior = 0.0;  // weight sum delta^2 / (2 sigma^2) (0: offsets off)
};

// What the start of a run was and what it cost (CategoricalResult::start).
struct StartReport {
  InitKind kind = InitKind::uniform;  // the start taken (automatic resolved; SIRT of 0 iterations: uniform)
  int iterations = 0;                 // SIRT's or TVR-DART's iterations (0: none ran)
  int evaluations = 0;                // TVR-DART's objective evaluations (0 for the others)
  bool budget_reached = false;        // TVR-DART stopped at its evaluation budget
  double seconds = 0.0;               // wall clock of the start
  // CategoricalOptions::keep_better_start: J of the start's labels (NaN: not
  // compared) and whether the run returned the start.
  double label_objective = NAN;
  bool kept = false;
};

// A run's start made once for several solvers on one problem whose options
// agree on it (init, init_sirt_iterations, init_tvr_dart*): dxct tune's
// candidates differ only in the TV weight and the learning rate, and a
// TVR-DART start costs about as much as their run.
struct CategoricalStart {
  at::Tensor theta;  // [N, m] float32
  StartReport report;
};
CategoricalStart make_categorical_start(const Problem& problem, const CategoricalOptions& options);
// The start options.init names on this problem (automatic resolved; SIRT
// of 0 iterations: uniform).
InitKind resolved_start(const Problem& problem, const CategoricalOptions& options);
// The TVR-DART start from a TVR-DART run already made on this problem with
// the start's options (init_tvr_dart, init_tvr_dart_iterations), which took
// `seconds`: dxct bench's tvr-dart row is that run.
CategoricalStart categorical_start_from_tvr_dart(const Problem& problem, const TvrDartResult& run, double seconds);

struct CategoricalResult {
  at::Tensor theta;   // [N, m] float32
  at::Tensor labels;  // [nz, ny, nx] uint8
  int iterations = 0;                // steps, of every run when tv_backoffs ran it again
  bool labels_stable = false;        // ended early: no label (nor offset) changed for stable_label_steps steps
  // keep_better_start: J of the final labels (NaN where not compared: a
  // warm start, a uniform start, no step run; start.label_objective is the
  // start's, start.kept whether theta and labels are the start's).
  double label_objective = NAN;
  std::vector<double> loss_history;  // data_loss + tv_weight * tv + offset_prior per step
  double residual = 0.0;             // of the final labels' one-hot state
  double mean_confidence = 0.0;      // mean_i max_k theta_ik
  // CategoricalOptions::tv_backoffs: how often the run ran again with a
  // weaker prior; J at the run's own TV weight of the last such run's labels
  // and whether they were kept (else the labels of the best run before it).
  int tv_backoffs = 0;
  double backoff_objective = NAN;
  bool backoff_kept = false;
  double tv_weight = 0.0;            // the TV weight of the run returned (all factors)
  double confident_fraction = 0.0;   // fraction with max_k theta_ik > 0.99
  bool finite = true;                // false: the run diverged (NaN/inf)
  double data_scale = 0.0;           // s, the data term's normalization
  // Offsets on: delta [N, m] float32 (1/mm) and the mean over voxels of
  // |delta_{i, label_i}| (the offset of each voxel's chosen material).
  at::Tensor offsets;
  double mean_abs_offset_per_mm = 0.0;
  StartReport start;  // the start (of the first grid's run when the grid is refined)
};

// s [2 b (d - dbar) + c (d^2 - v)] for the given surrogate values mu_hat;
// exposed for the Listing-1 reference test. With offsets ([N, m], defined)
// the candidates are mu_k + delta_ik.
at::Tensor modified_ideal_gradient(const at::Tensor& theta,
                                   const at::Tensor& mu_hat,
                                   const at::Tensor& b, const at::Tensor& c,
                                   const std::vector<double>& mu, double scale,
                                   const at::Tensor& offsets = {});

// dL/ddelta of OffsetOptions in closed form (the dtype of theta): surrogate_index
// [N] int64 defined (mode, sample) selects dmu_hat/ddelta = [k = index_i],
// undefined the expectation's theta_ik. sigma: one per material.
at::Tensor offset_gradient(const at::Tensor& theta, const at::Tensor& b, const at::Tensor& offsets,
                           const std::vector<double>& sigma, double weight, double scale,
                           const at::Tensor& surrogate_index = {});

// s N dJ/dtheta for the expectation surrogate (see GradientKind).
at::Tensor expectation_surrogate_gradient(const at::Tensor& theta, const at::Tensor& b,
                                          const at::Tensor& c, const std::vector<double>& mu,
                                          double scale);

class CategoricalSolver {
 public:
  CategoricalSolver(const Problem& problem, CategoricalOptions options);
  // From a start that make_categorical_start made for this problem (throws
  // std::invalid_argument when its size or kind is not what options ask for).
  CategoricalSolver(const Problem& problem, CategoricalOptions options, const CategoricalStart& start);
  ~CategoricalSolver();

  // Warm start from a given Theta ([N, m]); otherwise init per options.
  void set_theta(const at::Tensor& theta);
  // Voxels whose material is known (a scene's prior: air outside an object's
  // support, a solid rim): labels [N] int64, -1 for a free voxel, else the
  // material index. Fixed voxels hold the one-hot Theta of their material
  // from now on (every step puts them back), so they enter the forward
  // projection and the TV term with their known value. An undefined tensor
  // frees every voxel. Throws std::invalid_argument on a wrong size or index.
  void set_fixed_labels(const at::Tensor& labels);
  CategoricalStep step();
  // The objective a step measured, as run() records it in loss_history:
  // data_loss + the TV weight in effect (tv_weight with its ray and start
  // factors) * tv + offset_prior.
  double objective(const CategoricalStep& s) const { return s.data_loss + tv_weight_ * s.tv + s.offset_prior; }
  CategoricalResult run(const ProgressCallback& progress = {});

  const at::Tensor& theta() const { return theta_; }
  // delta [N, m] (1/mm); undefined when offsets are off.
  const at::Tensor& offsets() const { return delta_; }
  at::Tensor labels() const;
  double data_scale() const { return scale_; }
  // The start taken (options' automatic resolved, SIRT of 0 iterations
  // uniform): sirt, uniform or tvr_dart.
  InitKind start() const { return start_.kind; }
  // Residual sum_r w_r e_r^2 of the hard labels.
  double label_residual() const;
  // J(l) of CategoricalOptions::keep_better_start for the labels argmax_k
  // of theta ([N, m]), with the current offsets.
  double label_objective(const at::Tensor& theta) const;

 private:
  // start: given, or null to make it here.
  CategoricalSolver(const Problem& problem, CategoricalOptions options, const CategoricalStart* start);
  void reset_optimizer();
  // After Theta (and the offsets) were replaced: the surrogate cache, the
  // fixed voxels and a fresh optimizer.
  void restart_from_theta();
  bool fused_path() const;
  // The variants' path: separate tensor ops and torch::optim. Returns TV.
  double general_update(const at::Tensor& mu_hat, const at::Tensor& b, double residual);
  at::Tensor surrogate_values();
  // Puts the fixed voxels (set_fixed_labels) back to their one-hot rows.
  void apply_fixed();
  // sum_r w_r e_r^2 and TV(onehot(l)) for labels l [N] int64 (the voxels'
  // values mu_{l_i} + delta_{i, l_i} with offsets on).
  double residual_of(const at::Tensor& labels) const;
  double tv_of(const at::Tensor& labels) const;
  // keep_better_start: compares the start kept in start_theta_ with the
  // final state, keeps the better, and fills the result's fields, residual
  // included; false where there was nothing to compare.
  bool keep_start_if_better(CategoricalResult& out);
  // The step loop of run(): appends to out's iterations and loss history,
  // sets labels_stable and, on a non-finite loss, finite = false. False
  // when the progress callback stopped the run.
  bool run_steps(CategoricalResult& out, const ProgressCallback& progress);
  // J of theta's argmax labels with the given TV weight.
  double labels_objective_at(const at::Tensor& theta, double tv_weight) const;

  Problem problem_;
  CategoricalOptions options_;
  at::Tensor mu_;     // [m] float32
  at::Tensor c_;      // [N] squared-length back projection
  // Optimizable state: Theta and the optimizer's moments (Adam: both; SGD
  // with momentum: moment1). theta_next_ is the double buffer of the update.
  at::Tensor theta_, theta_next_, moment1_, moment2_;
  at::Tensor mu_hat_, mu_hat_next_;  // expectation surrogate of theta_ (cache)
  // Offsets (only allocated when options_.offsets.enabled): delta and its
  // optimizer's moments (on z = delta / sigma), sigma_k, and the material
  // each voxel's surrogate value came from (mode, sample) for the fused update.
  at::Tensor delta_, delta_moment1_, delta_moment2_, surrogate_index_;
  std::vector<double> sigma_;
  // Fixed voxels: their indices [F] int64, one-hot rows [F, m] and mu [F].
  at::Tensor fixed_index_, fixed_theta_, fixed_mu_;
  int64_t offset_steps_ = 0;
  int64_t optimizer_steps_ = 0;
  std::vector<float> inv_norm_;  // TV cache, rebuilt every step
  // General path: the optimizer's parameter (Theta, or the logits for
  // softmax) and a torch::optim optimizer over it.
  at::Tensor param_;
  std::unique_ptr<torch::optim::Optimizer> optimizer_;
  double scale_ = 1.0;
  double tv_weight_ = 0.0;  // options_.tv_weight times the factors above
  StartReport start_;
  // The constructor's start for keep_better_start (undefined: uniform, a
  // set_theta warm start, or after the first run).
  at::Tensor start_theta_;
  uint64_t step_count_ = 0;
};

}  // namespace dxct::recon
