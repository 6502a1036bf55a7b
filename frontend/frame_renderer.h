// Synthetic overhead-camera frames for tests and benchmarks (DESIGN.md "Camera model"): the
// fiducials of a MarkerMap seen by a pinhole + OpenCV-distortion camera at a fixed pose T_GC,
// with the body tags moved by a planar T_GB per frame.
//
// Rendering is an inverse warp with area sampling: every output pixel is split into
// supersample x supersample sub-pixels; the centre of each is undistorted (the normalised ray of
// a sub-pixel is bilinearly interpolated from exact cv::undistortPoints rays on a 4 px grid of
// pixel corners, an error below 1e-3 px for a mild lens), the ray is intersected with the planes of
// the layers, top first (body tags at their height, the robot's top plate, ground tags, the
// table), and the bit cell of the tag hit is read from libapriltag's canonical image
// (RenderTag); the pixel is the mean of its sub-pixels. Then a Gaussian blur (defocus), a
// lighting gradient (multiplicative gain linear in the pixel position, times a cos^4-like
// vignetting), additive Gaussian noise, and quantisation to 8 bits.
//
// Pixel convention: OpenCV's (pixel centres at integers), i.e. a tag corner that projects to
// (u, v) with cv::projectPoints is returned by libapriltag at (u + 0.5, v + 0.5)
// (frontend/tag_pose.h, AprilTagToOpenCvPixel).
#pragma once

#include <cstdint>
#include <ostream>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "core/se2.h"
#include "frontend/camera_model.h"
#include "frontend/markers.h"

namespace ofsfuse::frontend {

struct RenderOptions {
  int supersample = 4;          // sub-pixels per axis (area sampling); >= 1
  double blur_sigma_px = 0.6;   // Gaussian defocus, px; 0 = none
  double noise_sigma = 2.0;     // additive white noise, grey levels (0..255); 0 = none
  // Lighting: gain(u, v) = (1 + gradient_x (u - cx)/width + gradient_y (v - cy)/height)
  //                        * (1 - vignetting r^2), r = distance from the centre / half diagonal.
  double gradient_x = -0.25;
  double gradient_y = 0.10;
  double vignetting = 0.15;
  // Reflectances (grey levels at gain 1).
  double paper_white = 235.0;  // white cells of a tag (and its one-cell white margin)
  double ink_black = 25.0;     // black cells
  double table = 140.0;        // the table top around everything
  double plate = 90.0;         // the robot's top plate under the body tags
  // Radius of the robot's top plate (a disc about B's origin at the body tags' height, drawn
  // under them; it occludes ground tags as the robot would). 0 = no plate.
  double plate_radius_m = 0.13;
  // Lighting change per frame (frontend/lab_errors.h): the frame's radiance times
  // (1 + gain_sd N(0,1)) plus offset_sd N(0,1) grey levels, drawn from seed and k. 0 = none.
  double gain_sd = 0.0;
  double offset_sd = 0.0;
  std::uint64_t seed = 1;  // noise of frame k uses seed and k
};

// The seed's camera (DESIGN.md): 1280x720, 68 deg horizontal FOV (fx = fy = 640 / tan(34 deg)
// = 948.9 px), principal point at the image centre, mild barrel distortion
// (k1, k2, p1, p2, k3) = (-0.08, 0.02, 0.0005, -0.0003, 0).
CameraIntrinsics SeedCamera();
// Camera looking straight down (x_C = x_G, y_C = -y_G, z_C = -z_G) from height_m above the table
// at (x, y) = (0, 0), then tilted by small rotations about its own axes (rad): T_GC.
Eigen::Isometry3d DownwardCameraPose(double height_m, double tilt_x_rad = 0.0,
                                     double tilt_y_rad = 0.0, double yaw_rad = 0.0);
// T_CG as OpenCV's (rvec, tvec): x_C = R(rvec) x_G + tvec.
void ToRvecTvec(const Eigen::Isometry3d& T_CG, cv::Vec3d* rvec, cv::Vec3d* tvec);
Eigen::Isometry3d FromRvecTvec(const cv::Vec3d& rvec, const cv::Vec3d& tvec);

// The simulated testbed's fiducials (tag36h11): 3 body tags of 0.07 m at 0.09 m from B's origin,
// 120 deg apart, at body_height_m above the table; 4 ground tags of 0.08 m at (+-0.72, +-0.38) m,
// yaws 0, 0.3, -1.0, 2.0 rad. With the camera 1.16 m above the body tags (DownwardCameraPose
// of 1.16 + body_height_m) the view at the ground is ~1.63 x 0.92 m: the ground tags are always
// in view, the body tags while |x| <= 0.62 m and |y| <= 0.34 m (the phase2 motion keeps
// |x| <= 0.53, |y| <= 0.31).
MarkerMap TestbedMarkers(double body_height_m = 0.05);

// Several robots (ofsfuse simulate --robots N --images): per robot 3 body tags of 0.08 m at
// 0.10 m from B's origin (ids 10 + 3 r + k), 4 ground tags of 0.12 m at (+-1.25, +-0.68) m, for
// a camera FormationCameraHeight() above the body tags: at 2.2 m the seed camera sees
// ~3.0 x 1.7 m of the table, the tags ~34 px (body) and ~52 px (ground) wide.
MarkerMap FormationMarkers(const std::vector<std::string>& robots, double body_height_m = 0.05);
constexpr double kFormationCameraHeightM = 2.2;
// The plate radius for FormationMarkers (the body tags reach 0.17 m from B's origin).
constexpr double kFormationPlateRadiusM = 0.18;

class FrameRenderer {
 public:
  // InputError for a camera without a size, a marker family libapriltag lacks, a tag id outside
  // the family, or supersample < 1.
  FrameRenderer(const CameraIntrinsics& camera, const Eigen::Isometry3d& T_GC,
                const MarkerMap& markers, const RenderOptions& options = RenderOptions());

  // The 8-bit grey frame with the body at T_GB; frame_index selects the noise realisation.
  cv::Mat Render(const SE2d& T_GB, std::uint64_t frame_index = 0) const;
  // Motion blur: the mean of the ideal frames at the poses sampled over the exposure (one pose:
  // Render(T_GB)), then blur, lighting change, noise and quantisation as Render.
  cv::Mat Render(const std::vector<SE2d>& exposure, std::uint64_t frame_index) const;
  // Noise-free, unquantised, unblurred (CV_32F, grey levels): the area-sampled scene radiance
  // times the lighting gain.
  cv::Mat RenderIdeal(const SE2d& T_GB) const;

  // Several robots (a marker map with `robots`): one body pose per robot, in markers().robots'
  // order; each robot's body tags and plate move with its pose (InputError for a count that
  // differs from the map's robots; the one-pose calls above need a one-robot map). exposure:
  // [sample][robot], as Render's exposure list.
  cv::Mat RenderIdealRobots(const std::vector<SE2d>& T_GB) const;
  cv::Mat RenderRobots(const std::vector<std::vector<SE2d>>& exposure,
                       std::uint64_t frame_index) const;
  std::vector<int> VisibleTagsRobots(const std::vector<SE2d>& T_GB) const;

  // Ids of the tags whose four corners (plus a 2 px margin) project inside the image and that no
  // higher layer (body tag or plate) covers at any corner: the tags a detector can see.
  std::vector<int> VisibleTags(const SE2d& T_GB) const;
  // Corners of tag `marker` in OpenCV pixels (libapriltag's corner order) for body pose T_GB.
  std::vector<cv::Point2d> ProjectCorners(const Marker& marker, const SE2d& T_GB) const;

  const CameraIntrinsics& camera() const { return camera_; }
  const Eigen::Isometry3d& T_GC() const { return T_GC_; }
  const MarkerMap& markers() const { return markers_; }

 private:
  static constexpr int kMaxRobots = 8;
  struct TagTexture {
    const Marker* marker;
    int robot = 0;      // index into markers_.robots (0 in a one-robot map)
    cv::Mat bits;       // RenderTag image, CV_8U, total x total cells
    double cell_m;      // cell edge, m
    double half_total;  // half of the tag image's edge, m
  };
  cv::Mat Finish(cv::Mat radiance, std::uint64_t frame_index) const;
  // Scene radiance along the normalised camera ray (xn, yn, 1), body at T_GB.
  double Radiance(double xn, double yn, const SE2d* T_GB) const;
  // One pose per robot (plate_z_.size()).
  cv::Mat RenderIdealAt(const SE2d* T_GB) const;
  std::vector<int> VisibleTagsAt(const SE2d* T_GB) const;
  void CheckRobots(size_t poses) const;

  CameraIntrinsics camera_;
  Eigen::Isometry3d T_GC_;
  MarkerMap markers_;
  RenderOptions options_;
  std::vector<TagTexture> textures_;
  std::vector<double> plate_z_;  // per robot: the plate's height (its highest body tag; >= 0)
  cv::Mat corner_rays_;  // (height+1) x (width+1) CV_64FC2: normalised ray of each pixel corner
  cv::Mat gain_;         // height x width CV_32F lighting gain
};

struct RenderedFrame {
  double t = 0.0;
  std::string file;  // relative to the run folder: frames/NNNNNN.png
  SE2d T_GB;         // the true pose
  int body_tags_visible = 0, ground_tags_visible = 0;
};

// Files that differ from what the renderer drew (frontend/lab_errors.h): camera.yaml and
// markers.yaml then hold these (the calibrated intrinsics, the surveyed markers), and frame k
// is rendered over exposure[k] (motion blur; frames_truth.csv keeps poses[k], mid-exposure).
struct RenderedRunOptions {
  const CameraIntrinsics* written_camera = nullptr;  // nullptr: renderer.camera()
  const MarkerMap* written_markers = nullptr;        // nullptr: renderer.markers()
  std::vector<std::vector<SE2d>> exposure;           // empty, or one list per pose
};
// The frames RenderRunFrames wrote and the texts of the run's other files, for the caller to
// stage with its own outputs (io/output_set.h).
struct RenderedRunFiles {
  std::vector<RenderedFrame> frames;
  std::string frames_csv;        // DIR/frames.csv: t,file
  std::string frames_truth_csv;  // DIR/frames_truth.csv: t,x,y,yaw, the true pose of each frame
  std::string camera_yaml;       // DIR/camera.yaml: the intrinsics
  std::string markers_yaml;      // DIR/markers.yaml
};
// Renders one frame per (t, T_GB) and writes DIR/frames/NNNNNN.png (NNNNNN = 0-based index)
// directly, one image at a time; returns the other files as texts. Progress ("[k/N] t=..") and
// a warning per frame in which no body tag or no ground tag is visible go to *log (nullptr:
// silent). std::runtime_error when an image cannot be written.
RenderedRunFiles RenderRunFrames(const std::string& dir, const FrameRenderer& renderer,
                                 const std::vector<std::pair<double, SE2d>>& poses,
                                 std::ostream* log,
                                 const RenderedRunOptions& run = RenderedRunOptions());
// RenderRunFrames, then DIR/frames.csv, frames_truth.csv, camera.yaml and markers.yaml written
// (each atomically).
std::vector<RenderedFrame> WriteRenderedRun(const std::string& dir, const FrameRenderer& renderer,
                                            const std::vector<std::pair<double, SE2d>>& poses,
                                            std::ostream* log,
                                            const RenderedRunOptions& run = RenderedRunOptions());

// The frames WriteRenderedRun wrote (DIR/frames/...) as one video at `video_path`
// (cv::VideoWriter, FFmpeg backend, grey): codec "ffv1" (lossless: the video decodes to the
// PNGs' pixels) or "mjpg" (JPEG per frame, quality 95 by OpenCV's default: lossy). The container
// comes from the extension (.mkv, .avi). The nominal frame rate in the container is
// (N - 1) / (t_last - t_first); the exact frame times are the caller's (video_times.csv). The
// video is written to a temp file beside the target and renamed onto it at the end. InputError
// for an unknown codec or when this OpenCV build cannot write it into that container (the
// message names the alternative); std::runtime_error when a frame cannot be read back.
void WriteRenderedVideo(const std::string& dir, const std::vector<RenderedFrame>& frames,
                        const std::string& video_path, const std::string& codec);
// The same InputError as WriteRenderedVideo, found before any frame is rendered: writes and
// removes a one-frame probe video beside video_path.
void CheckVideoWritable(const std::string& video_path, const std::string& codec);

}  // namespace ofsfuse::frontend
