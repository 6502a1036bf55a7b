#include "pipeline/stage_cache.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

namespace ofsfuse::pipeline {
namespace {
namespace fs = std::filesystem;

class StageCacheTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("ofsfuse_stage_cache_" + std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string Write(const std::string& name, const std::string& text) {
    const std::string p = (dir_ / name).string();
    std::ofstream(p, std::ios::binary) << text;
    return p;
  }
  fs::path dir_;
};

TEST(Fnv1a64, KnownVectors) {
  // Reference values of the FNV-1a 64-bit hash (Fowler/Noll/Vo test suite).
  EXPECT_EQ(Fnv1a64(""), 0xcbf29ce484222325ull);
  EXPECT_EQ(Fnv1a64("a"), 0xaf63dc4c8601ec8cull);
  EXPECT_EQ(Fnv1a64("foobar"), 0x85944171f73967e8ull);
}

TEST_F(StageCacheTest, HashFileEqualsHashOfContent) {
  std::string big(200000, 'x');  // crosses the 64 kB read buffer
  big[123456] = 'y';
  EXPECT_EQ(HashFile(Write("big.bin", big)), Fnv1a64(big));
}

TEST_F(StageCacheTest, KeyFollowsContentAndOptions) {
  const std::string a = Write("a.csv", "t,x\n1,2\n");
  const nlohmann::json opt = {{"bias_dt_s", 1.0}};
  const std::string k1 = StageCache::Key(opt, {a});
  EXPECT_EQ(StageCache::Key(opt, {a}), k1);
  Write("a.csv", "t,x\n1,3\n");  // one byte differs
  const std::string k2 = StageCache::Key(opt, {a});
  EXPECT_NE(k2, k1);
  EXPECT_NE(StageCache::Key({{"bias_dt_s", 2.0}}, {a}), k2);
  Write("a.csv", "t,x\n1,2\n");  // back to the first content: same key as at first
  EXPECT_EQ(StageCache::Key(opt, {a}), k1);
}

TEST_F(StageCacheTest, UpToDateNeedsSameKeyAndAllOutputs) {
  const std::string out = Write("smooth.csv", "t,x,y,yaw\n0,0,0,0\n");
  {
    StageCache c(dir_.string());
    EXPECT_FALSE(c.UpToDate("smooth", "k1"));
    c.Record("smooth", "k1", {out});
  }
  StageCache c(dir_.string());  // read back from stages.json
  EXPECT_TRUE(c.UpToDate("smooth", "k1"));
  EXPECT_FALSE(c.UpToDate("smooth", "k2"));
  EXPECT_FALSE(c.UpToDate("kf", "k1"));
  fs::remove(out);
  EXPECT_FALSE(c.UpToDate("smooth", "k1"));
}

TEST_F(StageCacheTest, CorruptFileRerunsEverything) {
  const std::string out = Write("smooth.csv", "x");
  StageCache(dir_.string()).Record("smooth", "k1", {out});
  Write("stages.json", "{ not json");
  EXPECT_FALSE(StageCache(dir_.string()).UpToDate("smooth", "k1"));
}

TEST_F(StageCacheTest, InvalidateForgets) {
  const std::string out = Write("smooth.csv", "x");
  StageCache c(dir_.string());
  c.Record("smooth", "k1", {out});
  c.Invalidate("smooth");
  EXPECT_FALSE(StageCache(dir_.string()).UpToDate("smooth", "k1"));
}

}  // namespace
}  // namespace ofsfuse::pipeline
