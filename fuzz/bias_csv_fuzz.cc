// io::ParseBiasCsv on arbitrary text. An accepted file must survive the writer: WriteBiasCsv ->
// ReadBiasCsv gives the same samples bit for bit (the file goes through a scratch file in
// $TMPDIR, removed at exit).
#include <cstdio>

#include "core/error.h"
#include "fuzz/fuzz_util.h"
#include "fuzz/tmp_file.h"
#include "io/files.h"

namespace {

bool SameSample(const ofsfuse::BiasSample& a, const ofsfuse::BiasSample& b) {
  using ofsfuse::fuzz::Same;
  if (!Same(a.t, b.t) || a.sensor != b.sensor || a.has_additive != b.has_additive ||
      a.has_scale != b.has_scale || a.has_sd != b.has_sd) {
    return false;
  }
  for (int k = 0; k < 2; ++k) {
    if (!Same(a.b(k), b.b(k)) || !Same(a.s(k), b.s(k))) return false;
  }
  for (int k = 0; k < 4; ++k) {
    if (!Same(a.sd(k), b.sd(k))) return false;
  }
  return true;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace ofsfuse;
  const std::string text = fuzz::ToText(data, size);
  std::vector<BiasSample> samples;
  try {
    samples = io::ParseBiasCsv(text, "bias.csv");
  } catch (const InputError&) {
    return 0;
  }
  for (const BiasSample& s : samples) {
    FUZZ_CHECK(s.sensor >= 0);
    for (int k = 0; k < 4; ++k) FUZZ_CHECK(s.sd(k) >= 0.0);
  }
  static const struct Cleanup {
    ~Cleanup() { std::remove(fuzz::ScratchPath("bias").c_str()); }
  } cleanup;
  const std::string& path = fuzz::ScratchPath("bias");
  io::WriteBiasCsv(path, samples);
  const std::vector<BiasSample> again = io::ReadBiasCsv(path);
  FUZZ_CHECK(again.size() == samples.size());
  for (size_t k = 0; k < samples.size(); ++k) FUZZ_CHECK(SameSample(again[k], samples[k]));
  return 0;
}
