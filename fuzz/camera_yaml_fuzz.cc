// frontend::ParseCameraYaml (OpenCV FileStorage: YAML, XML or JSON text) on arbitrary text. An
// accepted file must give intrinsics that satisfy what camera_model.h promises.
#include <cmath>

#include "core/error.h"
#include "frontend/camera_model.h"
#include "fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace ofsfuse;
  const std::string text = fuzz::ToText(data, size);
  frontend::CameraIntrinsics intr;
  try {
    intr = frontend::ParseCameraYaml(text, "camera.yaml");
  } catch (const InputError&) {
    return 0;
  }
  FUZZ_CHECK(intr.K(0, 0) > 0.0 && intr.K(1, 1) > 0.0);
  FUZZ_CHECK(intr.K(1, 0) == 0.0 && intr.K(2, 0) == 0.0 && intr.K(2, 1) == 0.0);
  FUZZ_CHECK(intr.K(2, 2) == 1.0);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) FUZZ_CHECK(std::isfinite(intr.K(r, c)));
  }
  const int n = intr.dist.cols;
  FUZZ_CHECK(intr.dist.rows == 1 && intr.dist.type() == CV_64F);
  FUZZ_CHECK(n == 4 || n == 5 || n == 8 || n == 12 || n == 14);
  for (int k = 0; k < n; ++k) FUZZ_CHECK(std::isfinite(intr.dist.at<double>(0, k)));
  FUZZ_CHECK(intr.width > 0 && intr.height > 0);
  return 0;
}
