#include "pipeline/detect.h"

#include <Eigen/Cholesky>
#include <filesystem>
#include <optional>

#include <fmt/core.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/error.h"
#include "frontend/camera_model.h"
#include "frontend/markers.h"
#include "frontend/planar_pnp.h"
#include "io/csv.h"
#include "io/files.h"
#include "io/robots.h"

namespace ofsfuse::pipeline {

std::vector<FrameRef> ReadFramesCsv(const std::string& path) {
  const std::string text = io::ReadFile(path);
  const std::filesystem::path base = std::filesystem::path(path).parent_path();
  io::csv::LineReader lines(text);
  std::string_view line;
  int line_no = 0;
  if (!lines.Next(&line, &line_no)) {
    throw InputError(path + ":1:1: empty file, expected the header t,file");
  }
  const io::csv::Header header = io::csv::ParseHeader(line, path, line_no);
  const int col_t = header.Find("t"), col_file = header.Find("file");
  if (col_t < 0 || col_file < 0 || header.fields.size() != 2) {
    throw InputError(path + ":1:1: expected the header t,file");
  }
  std::vector<FrameRef> frames;
  std::vector<io::csv::Field> fields;
  while (lines.Next(&line, &line_no)) {
    io::csv::SplitFields(line, &fields);
    if (fields.size() != 2) io::csv::Fail(path, line_no, 1, "expected 2 fields (t,file)", line);
    FrameRef f;
    f.t = io::csv::ParseDouble(path, line_no, fields[col_t], "t");
    if (!frames.empty() && !(f.t > frames.back().t)) {
      io::csv::Fail(path, line_no, fields[col_t].column, "t must be strictly increasing",
                    fields[col_t].text);
    }
    if (fields[col_file].text.empty()) {
      io::csv::Fail(path, line_no, fields[col_file].column, "empty file name", "");
    }
    const std::filesystem::path p(std::string(fields[col_file].text));
    f.file = p.is_absolute() ? p.string() : (base / p).string();
    frames.push_back(f);
  }
  if (frames.empty()) throw InputError(path + ":2:1: no frames (expected rows t,file)");
  return frames;
}

std::vector<double> ReadVideoTimes(const std::string& path) {
  const std::string text = io::ReadFile(path);
  io::csv::LineReader lines(text);
  std::string_view line;
  int line_no = 0;
  if (!lines.Next(&line, &line_no)) throw InputError(path + ":1:1: empty file, expected header t");
  const io::csv::Header header = io::csv::ParseHeader(line, path, line_no);
  const int col = header.Find("t");
  if (col < 0) throw InputError(path + ":1:1: expected a header with a column t");
  std::vector<double> t;
  std::vector<io::csv::Field> fields;
  while (lines.Next(&line, &line_no)) {
    io::csv::SplitFields(line, &fields);
    if (fields.size() != header.fields.size()) {
      io::csv::Fail(path, line_no, 1,
                    fmt::format("expected {} fields like the header", header.fields.size()), line);
    }
    const double v = io::csv::ParseDouble(path, line_no, fields[col], "t");
    if (!t.empty() && !(v > t.back())) {
      io::csv::Fail(path, line_no, fields[col].column, "t must be strictly increasing",
                    fields[col].text);
    }
    t.push_back(v);
  }
  if (t.empty()) throw InputError(path + ":2:1: no rows");
  return t;
}

nlohmann::json DetectOptionsJson(const DetectOptions& o) {
  return {{"quad_decimate", o.tag.quad_decimate},
          {"quad_sigma", o.tag.quad_sigma},
          {"refine_edges", o.tag.refine_edges},
          {"decode_sharpening", o.tag.decode_sharpening},
          {"max_hamming", o.tag.max_hamming},
          {"roi", o.roi.enabled},
          {"roi_margin_px", o.roi.margin_px},
          {"roi_full_every", o.roi.full_every},
          {"corner_sigma_px", o.pnp.corner_sigma_px},
          {"ransac_min_corners", o.pnp.ransac_min_corners},
          {"ransac_threshold_px", o.pnp.ransac_threshold_px},
          {"pose", o.planar ? "planar" : "6dof"},
          {"fixed_ground", o.fixed_ground},
          {"max_tilt_deg", o.max_tilt_deg}};
}

FrameFixer::FrameFixer(const std::string& camera_yaml, const std::string& markers_yaml,
                       const DetectOptions& options)
    : camera_yaml_(camera_yaml),
      camera_(frontend::ReadCameraYaml(camera_yaml)),
      markers_(frontend::ReadMarkersYaml(markers_yaml)),
      options_(options) {
  tag_options_ = options.tag;
  tag_options_.family = markers_.family;
  planar_options_.corner_sigma_px = options.pnp.corner_sigma_px;
  planar_options_.outlier_threshold_px = options.pnp.ransac_threshold_px;
}

void FrameFixer::CheckSize(const cv::Mat& grey, const std::string& name) const {
  if (grey.cols != camera_.width || grey.rows != camera_.height) {
    throw InputError(fmt::format("{}: image is {}x{}, {} says {}x{}", name, grey.cols, grey.rows,
                                 camera_yaml_, camera_.width, camera_.height));
  }
}

bool FrameFixer::UpdateGround(const std::vector<frontend::TagDetection>& dets) {
  if (options_.fixed_ground && ground_) return false;
  auto g = frontend::SolveTagPnp(dets, markers_, frontend::MarkerFrame::kGround, camera_,
                                 options_.pnp);
  if (!g) return false;
  ground_ = g;
  return true;
}

bool FrameFixer::Solve(const std::vector<frontend::TagDetection>& dets, double t,
                       const std::string& name, DetectResult* r) {
  if (multi_robot()) {
    throw InputError(name + ": markers.yaml has `robots` (several robots): solved per robot by "
                            "FrameFixer::SolveRobots (ofsfuse detect --frames)");
  }
  ++r->frames;
  const bool ground_from_this_frame = UpdateGround(dets);
  if (!ground_) {
    r->rejected.push_back({t, name, "no ground tag seen yet", RejectedFrame::kNoGround});
    return false;
  }
  CameraFix c;
  c.t = t;
  c.has_cov = true;
  FixStats stats;
  stats.tags = static_cast<int>(dets.size());
  if (options_.planar) {
    // A T_CG reused from an earlier frame is treated as exact (its error is common to the
    // fixes sharing it), as in ofsfuse detect.
    const auto body = frontend::SolvePlanarPnp(dets, markers_, camera_, *ground_,
                                               planar_options_, ground_from_this_frame);
    if (!body) {
      r->rejected.push_back({t, name, "no body tag", RejectedFrame::kNoBody});
      return false;
    }
    for (const frontend::TagDetection& d : dets) {
      const frontend::Marker* m = markers_.Find(d.id);
      stats.body_corners_seen += (m && m->frame == frontend::MarkerFrame::kBody) ? 4 : 0;
    }
    c.T_GB = body->T_GB;
    c.cov = body->cov;
    stats.body_corners_used = body->num_corners;
    stats.body_rms_px = body->rms_px;
  } else {
    const auto body = frontend::SolveTagPnp(dets, markers_, frontend::MarkerFrame::kBody,
                                            camera_, options_.pnp);
    if (!body) {
      r->rejected.push_back({t, name, "no body tag", RejectedFrame::kNoBody});
      return false;
    }
    const frontend::PlanarFix fix =
        frontend::ComposePlanarFix(*ground_, *body, ground_from_this_frame);
    if (fix.tilt_rad > options_.max_tilt_deg * kPi / 180.0) {
      r->rejected.push_back({t, name,
                             fmt::format("body tilt {:.2f} deg > {:.2f} deg",
                                         fix.tilt_rad * 180.0 / kPi, options_.max_tilt_deg),
                             RejectedFrame::kTilted});
      return false;
    }
    c.T_GB = fix.T_GB;
    c.cov = fix.cov;
    stats.body_corners_used = body->num_inliers;
    stats.body_corners_seen = body->num_corners;
    stats.body_rms_px = body->rms_px;
    stats.tilt_deg = fix.tilt_rad * 180.0 / kPi;
  }
  sum_rms_ += stats.body_rms_px;
  r->fixes.push_back(c);
  r->fix_stats.push_back(stats);
  return true;
}

bool FrameFixer::SolveRobots(const std::vector<frontend::TagDetection>& dets, double t,
                             const std::string& name, DetectResult* r) {
  if (!options_.planar) {
    throw InputError("detect: several robots (markers.yaml `robots`) need --pose planar");
  }
  ++r->frames;
  r->robots = markers_.robots;
  // A T_CG reused from an earlier frame (no ground tag here, or --fixed-ground) still gives
  // the frame its row: the error is that frame's fit's (the rows of frames sharing one fit are
  // then correlated, which camera_frames.csv does not say; docs/multi_robot.md).
  UpdateGround(dets);
  if (!ground_) {
    r->rejected.push_back({t, name, "no ground tag seen yet", RejectedFrame::kNoGround});
    return false;
  }
  const size_t first = r->fixes.size();
  Eigen::Matrix3d JtJ = Eigen::Matrix3d::Zero();
  Eigen::Matrix<double, 3, 6> JtG = Eigen::Matrix<double, 3, 6>::Zero();
  for (size_t i = 0; i < markers_.robots.size(); ++i) {
    const std::string& robot = markers_.robots[i];
    std::vector<frontend::TagDetection> own;
    FixStats stats;
    stats.tags = static_cast<int>(dets.size());
    for (const frontend::TagDetection& d : dets) {
      const frontend::Marker* m = markers_.Find(d.id);
      if (m && m->frame == frontend::MarkerFrame::kBody && m->robot == robot) {
        own.push_back(d);
        stats.body_corners_seen += 4;
      }
    }
    const auto body = own.empty() ? std::nullopt
                                  : frontend::SolvePlanarPnp(own, markers_, camera_, *ground_,
                                                             planar_options_, false);
    if (!body) {
      r->rejected.push_back({t, name, "robot " + robot + ": no body tag", RejectedFrame::kNoBody});
      continue;
    }
    CameraFix c;
    c.t = t;
    c.has_cov = true;
    c.T_GB = body->T_GB;
    c.cov = body->own_cov;  // + J Sigma_f J^T below
    stats.body_corners_used = body->num_corners;
    stats.body_rms_px = body->rms_px;
    stats.ground_jacobian = body->ground_jacobian;
    const Cov3 J = io::SharedJacobian(c.T_GB);
    JtJ += J.transpose() * J;
    JtG += J.transpose() * body->ground_jacobian;
    sum_rms_ += stats.body_rms_px;
    r->fixes.push_back(c);
    r->fix_stats.push_back(stats);
    r->fix_robot.push_back(static_cast<int>(i));
  }
  if (r->fixes.size() == first) return false;
  // The least-squares rigid motion of G for the frame's fixes (detect.h SharedFrameError).
  const Eigen::Matrix<double, 3, 6> B = JtJ.ldlt().solve(JtG);
  SharedFrameError e;
  e.t = t;
  e.ground_cov = ground_->cov;
  e.cov = B * ground_->cov * B.transpose();
  e.cov = 0.5 * (e.cov + e.cov.transpose());
  e.fixes = static_cast<int>(r->fixes.size() - first);
  for (size_t k = first; k < r->fixes.size(); ++k) {
    const Cov3 J = io::SharedJacobian(r->fixes[k].T_GB);
    r->fixes[k].cov += J * e.cov * J.transpose();
    r->fixes[k].cov = 0.5 * (r->fixes[k].cov + r->fixes[k].cov.transpose());
  }
  r->shared.push_back(e);
  return true;
}

void FrameFixer::Finish(DetectResult* r) const {
  r->family = markers_.family;
  r->robots = markers_.robots;
  r->mean_body_rms_px = r->fixes.empty() ? 0.0 : sum_rms_ / r->fixes.size();
}

namespace {

// The sequential loop: one detector, frames in order.
class FrameDetector {
 public:
  FrameDetector(const std::string& camera_yaml, const std::string& markers_yaml,
                const DetectOptions& options)
      : fixer_(camera_yaml, markers_yaml, options), detector_(fixer_.tag_options(), options.roi) {}
  void Process(const cv::Mat& grey, double t, const std::string& name, DetectResult* r) {
    fixer_.CheckSize(grey, name);
    if (fixer_.multi_robot()) {
      fixer_.SolveRobots(detector_.Detect(grey, t), t, name, r);
    } else {
      fixer_.Solve(detector_.Detect(grey, t), t, name, r);
    }
  }
  void Finish(DetectResult* r) const { fixer_.Finish(r); }

 private:
  FrameFixer fixer_;
  frontend::TrackingTagDetector detector_;
};

void Progress(std::ostream* log, size_t i, size_t n, const DetectResult& r) {
  if (!log || n == 0) return;
  const size_t step = std::max<size_t>(1, n / 10);
  if ((i + 1) % step == 0 || i + 1 == n) {
    *log << fmt::format("  detect: frame {}/{}, {} fixes, {} rejected\n", i + 1, n,
                        r.fixes.size(), r.rejected.size());
  }
}

}  // namespace

DetectResult DetectFrames(const std::vector<FrameRef>& frames, const std::string& camera_yaml,
                          const std::string& markers_yaml, const DetectOptions& options,
                          std::ostream* log) {
  FrameDetector d(camera_yaml, markers_yaml, options);
  DetectResult r;
  for (size_t i = 0; i < frames.size(); ++i) {
    const cv::Mat grey = cv::imread(frames[i].file, cv::IMREAD_GRAYSCALE);
    if (grey.empty()) {
      throw InputError(frames[i].file + ": cannot read image (frame " + std::to_string(i + 1) +
                       " of frames.csv)");
    }
    d.Process(grey, frames[i].t, frames[i].file, &r);
    Progress(log, i, frames.size(), r);
  }
  d.Finish(&r);
  return r;
}

DetectResult DetectVideo(const std::string& video, const std::vector<double>& video_times,
                         const std::string& camera_yaml, const std::string& markers_yaml,
                         const DetectOptions& options, std::ostream* log) {
  cv::VideoCapture cap(video);
  if (!cap.isOpened()) throw InputError(video + ": cannot open video");
  const double fps = cap.get(cv::CAP_PROP_FPS);
  if (video_times.empty() && !(fps > 0.0)) {
    throw InputError(video + ": the video has no frame rate; give video_times.csv (column t)");
  }
  const double n_guess = cap.get(cv::CAP_PROP_FRAME_COUNT);
  FrameDetector d(camera_yaml, markers_yaml, options);
  DetectResult r;
  cv::Mat frame, grey;
  size_t k = 0;
  const size_t n = video_times.empty() ? static_cast<size_t>(std::max(0.0, n_guess))
                                       : video_times.size();
  while (cap.read(frame)) {
    if (!video_times.empty() && k >= video_times.size()) {
      throw InputError(fmt::format("{}: more frames than the {} rows of video_times.csv", video,
                                   video_times.size()));
    }
    if (frame.channels() == 1) {
      grey = frame;
    } else {
      cv::cvtColor(frame, grey, cv::COLOR_BGR2GRAY);
    }
    const double t = video_times.empty() ? k / fps : video_times[k];
    d.Process(grey, t, fmt::format("{}#{}", video, k), &r);
    Progress(log, k, n, r);
    ++k;
  }
  if (!video_times.empty() && k != video_times.size()) {
    throw InputError(fmt::format("{}: {} frames decoded, video_times.csv has {} rows", video, k,
                                 video_times.size()));
  }
  d.Finish(&r);
  return r;
}

}  // namespace ofsfuse::pipeline
