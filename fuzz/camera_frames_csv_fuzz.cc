// io::ParseCameraFramesCsv (camera_frames.csv, io/robots.h) on arbitrary text. An accepted file
// must have strictly increasing finite times and finite positive definite covariances, and
// survive the writer: CameraFramesCsvText -> ParseCameraFramesCsv gives the same rows bit for
// bit.
#include <Eigen/Cholesky>

#include "core/error.h"
#include "fuzz/pose_fuzz_util.h"
#include "io/robots.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace ofsfuse;
  const std::string text = fuzz::ToText(data, size);
  std::vector<io::FrameError> frames;
  try {
    frames = io::ParseCameraFramesCsv(text, "camera_frames.csv");
  } catch (const InputError&) {
    return 0;
  }
  for (size_t k = 0; k < frames.size(); ++k) {
    FUZZ_CHECK(std::isfinite(frames[k].t));
    if (k > 0) FUZZ_CHECK(frames[k].t > frames[k - 1].t);
    FUZZ_CHECK(frames[k].cov.allFinite());
    FUZZ_CHECK(Eigen::LLT<Cov3>(frames[k].cov).info() == Eigen::Success);
  }
  const std::string out = io::CameraFramesCsvText("again.csv", frames);
  const std::vector<io::FrameError> again = io::ParseCameraFramesCsv(out, "again.csv");
  FUZZ_CHECK(again.size() == frames.size());
  for (size_t k = 0; k < frames.size(); ++k) {
    FUZZ_CHECK(fuzz::Same(again[k].t, frames[k].t));
    FUZZ_CHECK(fuzz::SameCov(again[k].cov, frames[k].cov));
  }
  return 0;
}
