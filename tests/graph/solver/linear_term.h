// Test helper: r = sum_b A_b x_b - z (already whitened), a linear-Gaussian term on any blocks.
#pragma once

#include <ceres/cost_function.h>

#include <Eigen/Core>
#include <vector>

namespace ofsfuse::solver {

class LinearTerm final : public ceres::CostFunction {
 public:
  LinearTerm(std::vector<Eigen::MatrixXd> A, Eigen::VectorXd z)
      : A_(std::move(A)), z_(std::move(z)) {
    set_num_residuals(static_cast<int>(z_.size()));
    for (const auto& a : A_) mutable_parameter_block_sizes()->push_back(static_cast<int>(a.cols()));
  }
  bool Evaluate(double const* const* x, double* residuals, double** jacobians) const override {
    Eigen::Map<Eigen::VectorXd> r(residuals, z_.size());
    r = -z_;
    for (size_t b = 0; b < A_.size(); ++b) {
      r += A_[b] * Eigen::Map<const Eigen::VectorXd>(x[b], A_[b].cols());
      if (jacobians && jacobians[b]) {
        Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
            jacobians[b], A_[b].rows(), A_[b].cols()) = A_[b];
      }
    }
    return true;
  }
  const std::vector<Eigen::MatrixXd>& A() const { return A_; }
  const Eigen::VectorXd& z() const { return z_; }

 private:
  std::vector<Eigen::MatrixXd> A_;
  Eigen::VectorXd z_;
};

}  // namespace ofsfuse::solver
