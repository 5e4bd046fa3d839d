// The C++ side of gtsam-sys: a small facade over GTSAM that the cxx bridge in src/ffi.rs binds.
//
// Every GTSAM call that can throw is reached through a bridge function declared `Result` on the
// Rust side; the trycatch below turns any exception, not only std::exception, into that Result.
#pragma once

#include <memory>

#include <gtsam/config.h>
#include <gtsam/inference/Symbol.h>
#include <gtsam/linear/linearExceptions.h>
#include <gtsam/navigation/CombinedImuFactor.h>
#include <gtsam/navigation/ImuFactor.h>
#include <gtsam/nonlinear/ISAM2.h>
#include <gtsam/nonlinear/Marginals.h>
#include <gtsam/nonlinear/NonlinearFactorGraph.h>
#include <gtsam/nonlinear/Values.h>

#include "rust/cxx.h"

namespace rust {
namespace behavior {
// cxx picks this up in place of its default, which only catches std::exception.
template <typename Try, typename Fail>
static void trycatch(Try &&func, Fail &&fail) noexcept try {
  func();
} catch (const gtsam::IndeterminantLinearSystemException &e) {
  // GTSAM's own text spans a dozen lines and a dead URL; keep the part that names the variable.
  const std::string near = gtsam::DefaultKeyFormatter(e.nearbyVariable());
  fail(("IndeterminantLinearSystemException: the linear system is under-constrained near variable " +
        near)
           .c_str());
} catch (const std::exception &e) {
  fail(e.what());
} catch (...) {
  fail("GTSAM threw an exception that is not a std::exception");
}
}  // namespace behavior
}  // namespace rust

namespace vinept_gtsam {

// Shared structs, defined by the cxx-generated header.
struct Pose3;
struct Vec3;
struct Bias;
struct NavState;
struct ImuParams;
struct IsamParams;
struct LmParams;
struct BearingRange;
struct Linearized;
struct CameraObservation;
struct CameraCalibrationKeys;
struct GnssCalibrationKeys;

class Noise {
 public:
  explicit Noise(gtsam::SharedNoiseModel model) : model(std::move(model)) {}
  std::size_t dim() const { return model->dim(); }
  gtsam::SharedNoiseModel model;
};

std::unique_ptr<Noise> new_noise_diagonal(rust::Slice<const double> sigmas);
std::unique_ptr<Noise> new_noise_covariance(rust::Slice<const double> covariance);
std::unique_ptr<Noise> new_noise_robust(const Noise &base, std::uint8_t kernel, double k);

class Values {
 public:
  Values() = default;
  explicit Values(gtsam::Values values) : inner(std::move(values)) {}

  // replace = false inserts (and throws if the key exists), true updates (throws if it does not).
  void put_pose(std::uint64_t key, const Pose3 &pose, bool replace);
  void put_vector3(std::uint64_t key, const Vec3 &v, bool replace);
  void put_bias(std::uint64_t key, const Bias &bias, bool replace);
  void put_scalar(std::uint64_t key, double value, bool replace);
  void insert_all(const Values &other);
  void erase(std::uint64_t key);
  Pose3 pose(std::uint64_t key) const;
  Vec3 vector3(std::uint64_t key) const;
  Bias bias(std::uint64_t key) const;
  double scalar(std::uint64_t key) const;
  bool exists(std::uint64_t key) const { return inner.exists(key); }
  std::size_t size() const { return inner.size(); }
  rust::Vec<std::uint64_t> keys() const;
  void retract(std::uint64_t key, rust::Slice<const double> delta);

  gtsam::Values inner;
};

std::unique_ptr<Values> new_values();
std::unique_ptr<Values> clone_values(const Values &values);

class Preintegrated {
 public:
  Preintegrated(const ImuParams &params, const Bias &bias);
  void integrate(const Vec3 &acceleration, const Vec3 &angular_velocity, double dt);
  void reset(const Bias &bias);
  double delta_t() const;
  NavState predict(const NavState &state, const Bias &bias) const;
  rust::Vec<double> covariance() const;
  // The motion preintegrated so far, without the combined form's bias random walk (which only
  // the CombinedImuFactor between keyframes uses).
  gtsam::PreintegratedImuMeasurements motion() const;

  // Exactly one is set, as chosen by ImuParams::combined.
  std::unique_ptr<gtsam::PreintegratedImuMeasurements> plain_;
  std::unique_ptr<gtsam::PreintegratedCombinedMeasurements> combined_;

 private:
  const gtsam::PreintegrationType &base() const;
  // The preintegration's own parameters, whose gyroscope covariance each sample sets when the
  // noise grows with the rate (GTSAM reads it at every integrateMeasurement). The IMU factors
  // made from this preintegration share them, but take their noise from the covariance
  // integrated so far, and read only gravity and the like from them afterwards.
  boost::shared_ptr<gtsam::PreintegrationParams> params_;
  gtsam::Matrix3 gyroscope_covariance_;
  double gyroscope_rate_covariance_;
};

std::unique_ptr<Preintegrated> new_preintegrated(const ImuParams &params, const Bias &bias);

class Graph {
 public:
  Graph() = default;
  explicit Graph(gtsam::NonlinearFactorGraph graph) : inner(std::move(graph)) {}

  std::size_t size() const { return inner.size(); }
  void clear() { inner.resize(0); }
  void add_graph(const Graph &other) { inner.add(other.inner); }
  double error(const Values &values) const;
  Linearized linearize_factor(std::size_t index, const Values &values) const;

  void add_prior_pose(std::uint64_t key, const Pose3 &pose, const Noise &noise);
  void add_prior_vector3(std::uint64_t key, const Vec3 &v, const Noise &noise);
  void add_prior_bias(std::uint64_t key, const Bias &bias, const Noise &noise);
  void add_prior_scalar(std::uint64_t key, double value, const Noise &noise);
  void add_between_bias(std::uint64_t key1, std::uint64_t key2, const Noise &noise);
  void add_between_scalar(std::uint64_t key1, std::uint64_t key2, const Noise &noise);
  void add_between_point3(std::uint64_t key1, std::uint64_t key2, const Vec3 &displacement,
                          const Noise &noise);
  void add_gps(std::uint64_t key, const Vec3 &position, const Noise &noise);
  void add_gps_lever_arm(std::uint64_t key, const Vec3 &position, const Vec3 &lever_arm,
                         const Noise &noise);
  void add_gps_preintegrated(std::uint64_t pose_i, std::uint64_t velocity_i, std::uint64_t bias_i,
                             const Preintegrated &pim, const Vec3 &position,
                             const Vec3 &lever_arm, const Noise &noise);
  void add_gps_antenna(std::uint64_t pose_i, std::uint64_t velocity_i, std::uint64_t bias_i,
                       const GnssCalibrationKeys &calibration, const Preintegrated &pim,
                       const Vec3 &position, const Vec3 &lever_arm, const Vec3 &angular_velocity,
                       const Noise &noise);
  void add_attitude(std::uint64_t key, const Vec3 &nav_direction, const Vec3 &body_direction,
                    const Noise &noise);
  void add_heading(std::uint64_t key, double yaw, const Noise &noise);
  void add_biased_heading(std::uint64_t pose_key, std::uint64_t bias_key, double yaw,
                          const Noise &noise);
  void add_non_holonomic(std::uint64_t pose_key, std::uint64_t velocity_key, const Noise &noise);
  void add_non_holonomic_slip(std::uint64_t pose_key, std::uint64_t velocity_key,
                              std::uint64_t travel_key, double lateral_force, const Noise &noise);
  void add_wheel_odometry(std::uint64_t pose_i, std::uint64_t pose_j, std::uint64_t scale_key,
                          double distance, const Noise &noise);
  void add_bearing_range(std::uint64_t pose_key, std::uint64_t landmark_key, const Vec3 &bearing,
                         double range, const Noise &noise);
  void add_camera_observation(std::uint64_t pose_key, std::uint64_t landmark_key,
                              const CameraCalibrationKeys &calibration,
                              const CameraObservation &observation, const Noise &noise);
  void add_imu(std::uint64_t pose_i, std::uint64_t velocity_i, std::uint64_t pose_j,
               std::uint64_t velocity_j, std::uint64_t bias_i, const Preintegrated &pim);
  void add_combined_imu(std::uint64_t pose_i, std::uint64_t velocity_i, std::uint64_t pose_j,
                        std::uint64_t velocity_j, std::uint64_t bias_i, std::uint64_t bias_j,
                        const Preintegrated &pim);

  gtsam::NonlinearFactorGraph inner;
};

std::unique_ptr<Graph> new_graph();

class Isam {
 public:
  explicit Isam(const gtsam::ISAM2Params &params) : inner(params) {}
  void update(const Graph &factors, const Values &values);
  void update_again();
  std::unique_ptr<Values> estimate() const;
  // One variable's estimate, ISAM2::calculateEstimate<T>(key), without copying all the others.
  Pose3 estimate_pose(std::uint64_t key) const;
  Vec3 estimate_vector3(std::uint64_t key) const;
  Bias estimate_bias(std::uint64_t key) const;
  double estimate_scalar(std::uint64_t key) const;
  rust::Vec<double> marginal_covariance(std::uint64_t key) const;
  std::unique_ptr<Graph> factors() const;

  gtsam::ISAM2 inner;
};

std::unique_ptr<Isam> new_isam(const IsamParams &params);

class Marginals {
 public:
  Marginals(const gtsam::NonlinearFactorGraph &graph, const gtsam::Values &values)
      : inner(graph, values) {}
  rust::Vec<double> covariance(std::uint64_t key) const;

  gtsam::Marginals inner;
};

std::unique_ptr<Marginals> new_marginals(const Graph &graph, const Values &values);
std::unique_ptr<Values> levenberg_marquardt(const Graph &graph, const Values &initial,
                                            const LmParams &params);

BearingRange bearing_range_from_point(const Vec3 &point, rust::Slice<const double> covariance,
                                      double eigenvalue_floor);
rust::Vec<double> bearing_local_coordinates(const Vec3 &reference, const Vec3 &other);
std::uint64_t symbol(std::uint8_t chr, std::uint64_t index);
rust::String gtsam_version();

}  // namespace vinept_gtsam
