#include "factors/ofs_epoch_factor.h"

#include <gtest/gtest.h>

#include <memory>
#include <random>
#include <string>
#include <vector>

#include "core/se2.h"
#include "tests/test_sensors.h"

namespace ofsfuse::factors {
namespace {

using testutil::Sensor;

// Three sensors, each with a used and a down-weighted model (entry 2 i + u, as the builder's),
// non-diagonal S.
std::shared_ptr<const OfsModelTable> Table() {
  const OfsSensor sensors[3] = {Sensor(0.17, -0.09, 0.7, -1), Sensor(-0.22, 0.13, -2.0, +1),
                                Sensor(0.02, 0.25, 2.9, +1)};
  auto t = std::make_shared<OfsModelTable>();
  for (const OfsSensor& s : sensors) {
    Eigen::Matrix2d S;
    S << 2.0, 0.0, 0.4, 1.5;
    t->push_back({OfsCountFactor::CountsPerTwist(s), S});
    t->push_back({OfsCountFactor::CountsPerTwist(s), S / 10.0});
  }
  return t;
}

int BiasBlocks(BiasModel m) {
  return m == BiasModel::kNone ? 0 : m == BiasModel::kAdditive || m == BiasModel::kScale ? 1 : 2;
}

// The bias values of reading g (b, s, k per the layout), distinct per reading.
struct Bias {
  double b[2], s[2], k[1];
};
Bias BiasOf(int g) { return {{3.0 - g, -1.5 + 0.5 * g}, {-0.05 + 0.03 * g, 0.02 - 0.01 * g}, {0.3 - 0.2 * g}}; }

// The epoch factor's parameter blocks: poses, then per reading its bias blocks.
std::vector<const double*> Params(BiasModel m, const double* p0, const double* p1,
                                  const std::vector<Bias>& bias) {
  std::vector<const double*> params{p0, p1};
  for (const Bias& b : bias) {
    if (HasAdditive(m)) params.push_back(b.b);
    if (HasScale(m)) params.push_back(b.s);
    if (HasTurnLoss(m)) params.push_back(b.k);
  }
  return params;
}

const BiasModel kModels[] = {BiasModel::kNone, BiasModel::kAdditive, BiasModel::kScale,
                             BiasModel::kAdditiveScale, BiasModel::kLostCount};

// Each reading's rows (and EvaluateGroup of it) are exactly the per-reading factor's (OfsCountFactor::Create with the same
// shared model): residuals and Jacobians bit for bit, zero in the other readings' rows of a bias
// block; so the cost 0.5 |r|^2 and every J^T J block equal the sum over the separate factors (to
// 1e-12 relative; the sum is the same arithmetic in another order). For every bias model and
// 1-3 readings, one of them down-weighted.
TEST(OfsEpochFactor, EqualsTheSeparateReadingFactors) {
  const auto table = Table();
  const double p0[3] = {0.1, 0.2, 0.3}, p1[3] = {0.104, 0.197, 0.31};
  const Eigen::Vector2d z[3] = {{3.0, -4.0}, {-7.0, 2.0}, {0.5, 9.0}};
  for (BiasModel m : kModels) {
    for (int n = 1; n <= 3; ++n) {
      const std::string what = ToString(m) + " n " + std::to_string(n);
      std::vector<OfsEpochCost::Reading> readings;
      std::vector<Bias> bias;
      for (int g = 0; g < n; ++g) {
        const int sensor = (g + 1) % 3;  // sensors 1, 2, 0: the order is the caller's
        readings.push_back({sensor, 2 * sensor + (g == 1 ? 1 : 0), z[g]});
        bias.push_back(BiasOf(g));
      }
      std::unique_ptr<OfsEpochCost> fused(
          CreateOfsEpochFactor(m, table, readings.data(), n, 0.011));
      ASSERT_EQ(fused->num_residuals(), 2 * n);
      ASSERT_EQ(fused->num_groups(), n);
      const std::vector<const double*> params = Params(m, p0, p1, bias);
      const std::vector<int32_t>& sizes = fused->parameter_block_sizes();
      ASSERT_EQ(sizes.size(), params.size());
      std::vector<std::vector<double>> J(sizes.size());
      std::vector<double*> jp;
      for (size_t b = 0; b < sizes.size(); ++b) {
        J[b].assign(2 * n * sizes[b], -99.0);  // every entry must be written
        jp.push_back(J[b].data());
      }
      std::vector<double> r(2 * n);
      ASSERT_TRUE(fused->Evaluate(params.data(), r.data(), jp.data()));
      const int nb = BiasBlocks(m);
      double cost_sum = 0.0;
      Eigen::MatrixXd H_sum = Eigen::MatrixXd::Zero(6, 6);  // pose-pose block of J^T J
      for (int g = 0; g < n; ++g) {
        EXPECT_EQ(fused->sensor(g), readings[g].sensor);
        const OfsEpochCost::Group grp = fused->group(g);
        EXPECT_EQ(grp.first_row, 2 * g);
        EXPECT_EQ(grp.rows, 2);
        EXPECT_EQ(grp.block_mask, 3u | (((1u << nb) - 1u) << (2 + g * nb))) << what;
        const auto model = std::shared_ptr<const OfsCountModel>(table, &(*table)[readings[g].model]);
        std::unique_ptr<ceres::CostFunction> single(
            OfsCountFactor::Create(m, model, readings[g].counts, 0.011));
        std::vector<const double*> sp{p0, p1};
        for (int q = 0; q < nb; ++q) sp.push_back(params[2 + g * nb + q]);
        std::vector<std::vector<double>> SJ(sp.size());
        std::vector<double*> sjp;
        for (size_t b = 0; b < sp.size(); ++b) {
          SJ[b].assign(2 * single->parameter_block_sizes()[b], 0.0);
          sjp.push_back(SJ[b].data());
        }
        double sr[2];
        ASSERT_TRUE(single->Evaluate(sp.data(), sr, sjp.data()));
        EXPECT_EQ(r[2 * g], sr[0]) << what;
        EXPECT_EQ(r[2 * g + 1], sr[1]) << what;
        cost_sum += 0.5 * (sr[0] * sr[0] + sr[1] * sr[1]);
        for (int b = 0; b < 2; ++b) {
          for (int k = 0; k < 6; ++k) EXPECT_EQ(J[b][6 * g + k], SJ[b][k]) << what << " pose " << b;
        }
        for (int q = 0; q < nb; ++q) {
          const int fb = 2 + g * nb + q, size = sizes[fb];
          for (int row = 0; row < 2 * n; ++row) {
            for (int c = 0; c < size; ++c) {
              const double expect = row / 2 == g ? SJ[2 + q][(row - 2 * g) * size + c] : 0.0;
              EXPECT_EQ(J[fb][row * size + c], expect) << what << " bias block " << fb;
            }
          }
        }
        Eigen::Matrix<double, 2, 6> Jp;
        for (int row = 0; row < 2; ++row) {
          for (int c = 0; c < 3; ++c) {
            Jp(row, c) = SJ[0][row * 3 + c];
            Jp(row, 3 + c) = SJ[1][row * 3 + c];
          }
        }
        H_sum += Jp.transpose() * Jp;
        // The group alone (Ceres' view: one residual block per reading): the same bits.
        std::vector<std::vector<double>> GJ(sizes.size());
        std::vector<double*> gjp(sizes.size(), nullptr);
        for (size_t b = 0; b < sizes.size(); ++b) {
          if (!((grp.block_mask >> b) & 1u)) continue;
          GJ[b].assign(2 * sizes[b], -99.0);
          gjp[b] = GJ[b].data();
        }
        double gr[2];
        ASSERT_TRUE(fused->EvaluateGroup(g, params.data(), gr, gjp.data()));
        EXPECT_EQ(gr[0], sr[0]) << what;
        EXPECT_EQ(gr[1], sr[1]) << what;
        for (int b = 0; b < 2; ++b) {
          for (int k = 0; k < 6; ++k) EXPECT_EQ(GJ[b][k], SJ[b][k]) << what << " group pose " << b;
        }
        for (int q = 0; q < nb; ++q) {
          const int fb = 2 + g * nb + q;
          for (int k = 0; k < 2 * sizes[fb]; ++k) {
            EXPECT_EQ(GJ[fb][k], SJ[2 + q][k]) << what << " group bias block " << fb;
          }
        }
        double gr_only[2];
        ASSERT_TRUE(fused->EvaluateGroup(g, params.data(), gr_only, nullptr));
        EXPECT_EQ(gr_only[0], sr[0]) << what;
      }
      Eigen::MatrixXd Jf(2 * n, 6);
      for (int row = 0; row < 2 * n; ++row) {
        for (int c = 0; c < 3; ++c) {
          Jf(row, c) = J[0][row * 3 + c];
          Jf(row, 3 + c) = J[1][row * 3 + c];
        }
      }
      const double cost = 0.5 * Eigen::Map<const Eigen::VectorXd>(r.data(), 2 * n).squaredNorm();
      EXPECT_NEAR(cost, cost_sum, 1e-12 * cost_sum) << what;
      EXPECT_LE((Jf.transpose() * Jf - H_sum).cwiseAbs().maxCoeff(),
                1e-12 * H_sum.cwiseAbs().maxCoeff())
          << what;
    }
  }
}

// The analytic Jacobians of every block against central differences (each parameter +- 1e-6,
// yaw wrapped), to 1e-6 relative (the per-reading factor's test's tolerance), for every bias model, three readings, at theta 0, across the small-angle
// branch and the yaw wrap.
TEST(OfsEpochFactor, JacobiansMatchCentralDifferences) {
  const auto table = Table();
  const double thetas[] = {0.0, 9.9e-4, 1.01e-3, -0.3};
  const double yaws0[] = {0.2, kPi - 1e-4};
  const std::vector<OfsEpochCost::Reading> readings = {
      {0, 0, {3.0, -4.0}}, {1, 3, {-7.0, 2.0}}, {2, 4, {0.5, 9.0}}};
  const std::vector<Bias> bias = {BiasOf(0), BiasOf(1), BiasOf(2)};
  for (BiasModel m : kModels) {
    std::unique_ptr<OfsEpochCost> cost(CreateOfsEpochFactor(m, table, readings.data(), 3, 0.01));
    const int nr = cost->num_residuals();
    for (double yaw0 : yaws0) {
      for (double theta : thetas) {
        const std::string what =
            ToString(m) + " yaw0 " + std::to_string(yaw0) + " theta " + std::to_string(theta);
        const double p0[3] = {0.1, 0.2, yaw0};
        const double p1[3] = {0.1 + 0.004, 0.2 - 0.003, WrapAngle(yaw0 + theta)};
        std::vector<const double*> params = Params(m, p0, p1, bias);
        const int n = static_cast<int>(params.size());
        std::vector<std::vector<double>> J(n);
        std::vector<double*> jp(n);
        for (int i = 0; i < n; ++i) {
          J[i].assign(nr * cost->parameter_block_sizes()[i], 0.0);
          jp[i] = J[i].data();
        }
        std::vector<double> r(nr), rp(nr), rm(nr);
        ASSERT_TRUE(cost->Evaluate(params.data(), r.data(), jp.data()));
        const double h = 1e-6;
        for (int i = 0; i < n; ++i) {
          const int size = cost->parameter_block_sizes()[i];
          const double* original = params[i];
          for (int c = 0; c < size; ++c) {
            std::vector<double> plus(params[i], params[i] + size), minus = plus;
            plus[c] += h;
            minus[c] -= h;
            if (i < 2 && c == 2) {
              plus[c] = WrapAngle(plus[c]);
              minus[c] = WrapAngle(minus[c]);
            }
            params[i] = plus.data();
            ASSERT_TRUE(cost->Evaluate(params.data(), rp.data(), nullptr));
            params[i] = minus.data();
            ASSERT_TRUE(cost->Evaluate(params.data(), rm.data(), nullptr));
            params[i] = original;
            for (int row = 0; row < nr; ++row) {
              const double num = (rp[row] - rm[row]) / (2 * h), an = J[i][row * size + c];
              EXPECT_NEAR(an, num, 1e-6 * (1.0 + std::abs(num)))
                  << what << " block " << i << " row " << row << " col " << c;
            }
          }
        }
      }
    }
  }
}

TEST(OfsEpochFactor, RejectsMoreReadingsThanItHolds) {
  const auto table = Table();
  const std::vector<OfsEpochCost::Reading> four(4);
  EXPECT_THROW(CreateOfsEpochFactor(BiasModel::kScale, table, four.data(), 4, 0.01),
               std::logic_error);
  EXPECT_THROW(CreateOfsEpochFactor(BiasModel::kScale, table, four.data(), 0, 0.01),
               std::logic_error);
}

}  // namespace
}  // namespace ofsfuse::factors
