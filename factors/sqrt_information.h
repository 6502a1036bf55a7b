// Square-root information of a covariance, computed once per factor (STYLE.md): the upper
// triangular S with S^T S = cov^-1, so that r = S e has identity covariance when e ~ N(0, cov).
#pragma once

#include <cmath>
#include <stdexcept>

#include <Eigen/Cholesky>
#include <Eigen/Core>

namespace ofsfuse::factors {

// Throws std::invalid_argument when cov is not symmetric positive definite (callers that read
// files validate first and raise InputError with the file position).
template <int N>
Eigen::Matrix<double, N, N> SqrtInformation(const Eigen::Matrix<double, N, N>& cov) {
  using MatN = Eigen::Matrix<double, N, N>;
  const MatN sym = 0.5 * (cov + cov.transpose());
  Eigen::LLT<MatN> llt_cov(sym);
  if (llt_cov.info() != Eigen::Success || !sym.allFinite()) {
    throw std::invalid_argument("SqrtInformation: covariance is not positive definite");
  }
  const MatN info = llt_cov.solve(MatN::Identity());
  Eigen::LLT<MatN> llt_info(0.5 * (info + info.transpose()));
  return llt_info.matrixU();
}

// Diagonal case: S = diag(1 / sigma).
template <int N>
Eigen::Matrix<double, N, N> SqrtInformationFromSigmas(const Eigen::Matrix<double, N, 1>& sigma) {
  if (!(sigma.array() > 0.0).all() || !sigma.allFinite()) {
    throw std::invalid_argument("SqrtInformationFromSigmas: sigmas must be positive");
  }
  return sigma.cwiseInverse().asDiagonal();
}

}  // namespace ofsfuse::factors
