#include "gtsam-sys/cpp/facade.h"

#include <gtsam/geometry/BearingRange.h>
#include <gtsam/geometry/Unit3.h>
#include <gtsam/inference/Symbol.h>
#include <gtsam/navigation/AttitudeFactor.h>
#include <gtsam/navigation/GPSFactor.h>
#include <gtsam/nonlinear/LevenbergMarquardtOptimizer.h>
#include <gtsam/nonlinear/PriorFactor.h>
#include <gtsam/sam/BearingRangeFactor.h>
#include <gtsam/slam/BetweenFactor.h>

#include <Eigen/Eigenvalues>
#include <stdexcept>
#include <string>

#include "gtsam-sys/cpp/BiasedHeadingFactor.h"
#include "gtsam-sys/cpp/CameraObservationFactor.h"
#include "gtsam-sys/cpp/GpsLeverArmFactor.h"
#include "gtsam-sys/cpp/GpsAntennaFactor.h"
#include "gtsam-sys/cpp/PreintegratedGpsFactor.h"
#include "gtsam-sys/cpp/HeadingFactor.h"
#include "gtsam-sys/cpp/NonHolonomicFactor.h"
#include "gtsam-sys/cpp/NonHolonomicSlipFactor.h"
#include "gtsam-sys/cpp/WheelOdometryFactor.h"
#include "gtsam-sys/src/ffi.rs.h"

namespace vinept_gtsam {
namespace {

using gtsam::Matrix;
using gtsam::Matrix3;
using gtsam::Vector;
using gtsam::Vector3;

Vector3 to_eigen(const Vec3 &v) { return Vector3(v.x, v.y, v.z); }
Vec3 to_vec3(const Vector3 &v) { return Vec3{v.x(), v.y(), v.z()}; }

Matrix3 to_matrix3(const std::array<double, 9> &m) {
  Matrix3 out;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out(r, c) = m[3 * r + c];
  return out;
}

std::array<double, 9> to_array9(const Matrix3 &m) {
  std::array<double, 9> out{};
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out[3 * r + c] = m(r, c);
  return out;
}

rust::Vec<double> to_row_major(const Matrix &m) {
  rust::Vec<double> out;
  out.reserve(m.size());
  for (Eigen::Index r = 0; r < m.rows(); ++r)
    for (Eigen::Index c = 0; c < m.cols(); ++c) out.push_back(m(r, c));
  return out;
}

// A square row-major matrix from a slice whose length must be a perfect square.
Matrix square_from(rust::Slice<const double> data, const char *what) {
  std::size_t n = 0;
  while (n * n < data.size()) ++n;
  if (n == 0 || n * n != data.size())
    throw std::invalid_argument(std::string(what) + ": expected a square matrix, got " +
                                std::to_string(data.size()) + " numbers");
  Matrix m(n, n);
  for (std::size_t r = 0; r < n; ++r)
    for (std::size_t c = 0; c < n; ++c) m(r, c) = data[n * r + c];
  return m;
}

gtsam::Pose3 to_gtsam(const Pose3 &p) {
  return gtsam::Pose3(gtsam::Rot3(to_matrix3(p.rotation)),
                      gtsam::Point3(p.translation[0], p.translation[1], p.translation[2]));
}

Pose3 from_gtsam(const gtsam::Pose3 &p) {
  const Vector3 t = p.translation();
  return Pose3{to_array9(p.rotation().matrix()), {t.x(), t.y(), t.z()}};
}

gtsam::imuBias::ConstantBias to_gtsam(const Bias &b) {
  return gtsam::imuBias::ConstantBias(
      Vector3(b.accelerometer[0], b.accelerometer[1], b.accelerometer[2]),
      Vector3(b.gyroscope[0], b.gyroscope[1], b.gyroscope[2]));
}

Bias from_gtsam(const gtsam::imuBias::ConstantBias &b) {
  const Vector3 a = b.accelerometer(), g = b.gyroscope();
  return Bias{{a.x(), a.y(), a.z()}, {g.x(), g.y(), g.z()}};
}

void require_finite(const Vector &v, const char *what) {
  if (!v.allFinite()) throw std::invalid_argument(std::string(what) + " is not finite");
}

void require_dim(const Noise &noise, std::size_t dim, const char *factor) {
  if (noise.dim() != dim)
    throw std::invalid_argument(std::string(factor) + " needs a noise model of dimension " +
                                std::to_string(dim) + ", got " + std::to_string(noise.dim()));
}

template <typename T>
void put(gtsam::Values &values, std::uint64_t key, const T &value, bool replace) {
  if (replace)
    values.update(key, value);
  else
    values.insert(key, value);
}

}  // namespace

// ------------------------------------------------------------------------------------- noise

std::unique_ptr<Noise> new_noise_diagonal(rust::Slice<const double> sigmas) {
  Vector s(sigmas.size());
  for (std::size_t i = 0; i < sigmas.size(); ++i) s(i) = sigmas[i];
  require_finite(s, "noise sigmas");
  if (s.size() == 0 || (s.array() <= 0).any())
    throw std::invalid_argument("noise sigmas must be positive");
  return std::make_unique<Noise>(gtsam::noiseModel::Diagonal::Sigmas(s));
}

std::unique_ptr<Noise> new_noise_covariance(rust::Slice<const double> covariance) {
  const Matrix cov = square_from(covariance, "noise covariance");
  require_finite(Eigen::Map<const Vector>(cov.data(), cov.size()), "noise covariance");
  // GTSAM would factor an indefinite matrix into garbage without a word: check first.
  if (!cov.isApprox(cov.transpose(), 1e-9))
    throw std::invalid_argument("noise covariance is not symmetric");
  Eigen::LLT<Matrix> llt(cov);
  if (llt.info() != Eigen::Success)
    throw std::invalid_argument("noise covariance is not positive definite");
  return std::make_unique<Noise>(gtsam::noiseModel::Gaussian::Covariance(cov));
}

std::unique_ptr<Noise> new_noise_robust(const Noise &base, std::uint8_t kernel, double k) {
  if (!(k > 0)) throw std::invalid_argument("robust kernel parameter must be positive");
  gtsam::noiseModel::mEstimator::Base::shared_ptr estimator;
  switch (kernel) {
    case 0: estimator = gtsam::noiseModel::mEstimator::Huber::Create(k); break;
    case 1: estimator = gtsam::noiseModel::mEstimator::Cauchy::Create(k); break;
    default: throw std::invalid_argument("unknown robust kernel " + std::to_string(kernel));
  }
  return std::make_unique<Noise>(gtsam::noiseModel::Robust::Create(estimator, base.model));
}

// ------------------------------------------------------------------------------------ values

std::unique_ptr<Values> new_values() { return std::make_unique<Values>(); }
std::unique_ptr<Values> clone_values(const Values &values) {
  return std::make_unique<Values>(values.inner);
}

void Values::put_pose(std::uint64_t key, const Pose3 &pose, bool replace) {
  put(inner, key, to_gtsam(pose), replace);
}
void Values::put_vector3(std::uint64_t key, const Vec3 &v, bool replace) {
  put(inner, key, to_eigen(v), replace);
}
void Values::put_bias(std::uint64_t key, const Bias &bias, bool replace) {
  put(inner, key, to_gtsam(bias), replace);
}
void Values::put_scalar(std::uint64_t key, double value, bool replace) {
  put(inner, key, value, replace);
}
void Values::insert_all(const Values &other) { inner.insert(other.inner); }
void Values::erase(std::uint64_t key) { inner.erase(key); }

Pose3 Values::pose(std::uint64_t key) const { return from_gtsam(inner.at<gtsam::Pose3>(key)); }
Vec3 Values::vector3(std::uint64_t key) const { return to_vec3(inner.at<Vector3>(key)); }
Bias Values::bias(std::uint64_t key) const {
  return from_gtsam(inner.at<gtsam::imuBias::ConstantBias>(key));
}
double Values::scalar(std::uint64_t key) const { return inner.at<double>(key); }

rust::Vec<std::uint64_t> Values::keys() const {
  rust::Vec<std::uint64_t> out;
  for (const gtsam::Key k : inner.keys()) out.push_back(k);
  return out;
}

void Values::retract(std::uint64_t key, rust::Slice<const double> delta) {
  const std::size_t dim = inner.at(key).dim();
  if (delta.size() != dim)
    throw std::invalid_argument("retract " + gtsam::DefaultKeyFormatter(key) + ": delta has " +
                                std::to_string(delta.size()) + " numbers, the variable has " +
                                std::to_string(dim) + " dimensions");
  gtsam::VectorValues d;
  d.insert(key, Eigen::Map<const Vector>(delta.data(), delta.size()));
  inner = inner.retract(d);
}

// ----------------------------------------------------------------------- IMU preintegration

namespace {
template <typename P>
void set_common(P &p, const ImuParams &params) {
  p.accelerometerCovariance = to_matrix3(params.accelerometer_covariance);
  p.gyroscopeCovariance = to_matrix3(params.gyroscope_covariance);
  p.integrationCovariance = to_matrix3(params.integration_covariance);
}
}  // namespace

Preintegrated::Preintegrated(const ImuParams &params, const Bias &bias)
    : gyroscope_covariance_(to_matrix3(params.gyroscope_covariance)),
      gyroscope_rate_covariance_(params.gyroscope_rate_covariance) {
  if (!(params.gravity > 0)) throw std::invalid_argument("gravity must be positive");
  if (!(gyroscope_rate_covariance_ >= 0) || !std::isfinite(gyroscope_rate_covariance_))
    throw std::invalid_argument("gyroscope rate covariance must be finite and not negative");
  if (params.combined) {
    // MakeSharedU: the navigation frame's z axis points up (ENU), gravity is -g z.
    auto p = gtsam::PreintegrationCombinedParams::MakeSharedU(params.gravity);
    set_common(*p, params);
    p->biasAccCovariance = to_matrix3(params.bias_accelerometer_covariance);
    p->biasOmegaCovariance = to_matrix3(params.bias_gyroscope_covariance);
    // GTSAM 4.1 and 4.2 add this "covariance of the bias used for preintegration" to the white
    // noise of every sample (as a density), so any value makes the IMU look noisier than its
    // densities say. The bias is a variable of the graph, with its own prior and random walk:
    // nothing is left for this term to model.
#if GTSAM_VERSION_NUMERIC >= 40200
    p->biasAccOmegaInit = gtsam::Matrix6::Zero();
#else
    p->biasAccOmegaInt = gtsam::Matrix6::Zero();
#endif
    combined_ = std::make_unique<gtsam::PreintegratedCombinedMeasurements>(p, to_gtsam(bias));
    params_ = p;
  } else {
    auto p = gtsam::PreintegrationParams::MakeSharedU(params.gravity);
    set_common(*p, params);
    plain_ = std::make_unique<gtsam::PreintegratedImuMeasurements>(p, to_gtsam(bias));
    params_ = p;
  }
}

std::unique_ptr<Preintegrated> new_preintegrated(const ImuParams &params, const Bias &bias) {
  return std::make_unique<Preintegrated>(params, bias);
}

const gtsam::PreintegrationType &Preintegrated::base() const {
  if (combined_) return *combined_;
  return *plain_;
}

void Preintegrated::integrate(const Vec3 &acceleration, const Vec3 &angular_velocity, double dt) {
  const Vector3 a = to_eigen(acceleration), w = to_eigen(angular_velocity);
  require_finite(a, "IMU acceleration");
  require_finite(w, "IMU angular velocity");
  if (!(dt > 0) || !std::isfinite(dt))
    throw std::invalid_argument("IMU integration step must be positive, got " + std::to_string(dt));
  if (gyroscope_rate_covariance_ > 0)
    params_->gyroscopeCovariance =
        gyroscope_covariance_ + gyroscope_rate_covariance_ * w.squaredNorm() * gtsam::Matrix3::Identity();
  if (combined_)
    combined_->integrateMeasurement(a, w, dt);
  else
    plain_->integrateMeasurement(a, w, dt);
}

void Preintegrated::reset(const Bias &bias) {
  if (combined_) {
    combined_->resetIntegrationAndSetBias(to_gtsam(bias));
  } else {
    plain_->resetIntegrationAndSetBias(to_gtsam(bias));
  }
}

double Preintegrated::delta_t() const { return base().deltaTij(); }

NavState Preintegrated::predict(const NavState &state, const Bias &bias) const {
  const gtsam::NavState start(to_gtsam(state.pose), Vector3(state.velocity.x, state.velocity.y,
                                                            state.velocity.z));
  const gtsam::NavState end = base().predict(start, to_gtsam(bias));
  return NavState{from_gtsam(end.pose()), to_vec3(end.velocity())};
}

rust::Vec<double> Preintegrated::covariance() const {
  if (combined_) return to_row_major(combined_->preintMeasCov());
  return to_row_major(plain_->preintMeasCov());
}

gtsam::PreintegratedImuMeasurements Preintegrated::motion() const {
  if (plain_) return *plain_;
  return gtsam::PreintegratedImuMeasurements(base(),
                                             combined_->preintMeasCov().topLeftCorner<9, 9>());
}

// ------------------------------------------------------------------------------------- graph

std::unique_ptr<Graph> new_graph() { return std::make_unique<Graph>(); }

double Graph::error(const Values &values) const { return inner.error(values.inner); }

Linearized Graph::linearize_factor(std::size_t index, const Values &values) const {
  if (index >= inner.size())
    throw std::out_of_range("factor " + std::to_string(index) + " of a graph of " +
                            std::to_string(inner.size()));
  auto factor = boost::dynamic_pointer_cast<gtsam::NoiseModelFactor>(inner.at(index));
  if (!factor) throw std::invalid_argument("factor " + std::to_string(index) + " has no noise model");
  std::vector<Matrix> H(factor->size());
  const Vector e = factor->unwhitenedError(values.inner, H);
  Linearized out;
  out.error = to_row_major(e);
  for (const Matrix &h : H) {
    out.columns.push_back(static_cast<std::size_t>(h.cols()));
    for (double x : to_row_major(h)) out.jacobians.push_back(x);
  }
  return out;
}

void Graph::add_prior_pose(std::uint64_t key, const Pose3 &pose, const Noise &noise) {
  require_dim(noise, 6, "pose prior");
  inner.emplace_shared<gtsam::PriorFactor<gtsam::Pose3>>(key, to_gtsam(pose), noise.model);
}

void Graph::add_prior_vector3(std::uint64_t key, const Vec3 &v, const Noise &noise) {
  require_dim(noise, 3, "vector prior");
  inner.emplace_shared<gtsam::PriorFactor<Vector3>>(key, to_eigen(v), noise.model);
}

void Graph::add_prior_bias(std::uint64_t key, const Bias &bias, const Noise &noise) {
  require_dim(noise, 6, "IMU bias prior");
  inner.emplace_shared<gtsam::PriorFactor<gtsam::imuBias::ConstantBias>>(key, to_gtsam(bias),
                                                                         noise.model);
}

void Graph::add_prior_scalar(std::uint64_t key, double value, const Noise &noise) {
  require_dim(noise, 1, "scalar prior");
  if (!std::isfinite(value)) throw std::invalid_argument("scalar prior is not finite");
  inner.emplace_shared<gtsam::PriorFactor<double>>(key, value, noise.model);
}

void Graph::add_between_bias(std::uint64_t key1, std::uint64_t key2, const Noise &noise) {
  require_dim(noise, 6, "IMU bias random walk");
  inner.emplace_shared<gtsam::BetweenFactor<gtsam::imuBias::ConstantBias>>(
      key1, key2, gtsam::imuBias::ConstantBias(), noise.model);
}

void Graph::add_between_scalar(std::uint64_t key1, std::uint64_t key2, const Noise &noise) {
  require_dim(noise, 1, "scalar random walk");
  inner.emplace_shared<gtsam::BetweenFactor<double>>(key1, key2, 0.0, noise.model);
}

void Graph::add_between_point3(std::uint64_t key1, std::uint64_t key2, const Vec3 &displacement,
                               const Noise &noise) {
  require_dim(noise, 3, "point between-factor");
  inner.emplace_shared<gtsam::BetweenFactor<gtsam::Point3>>(key1, key2, to_eigen(displacement),
                                                            noise.model);
}

void Graph::add_gps(std::uint64_t key, const Vec3 &position, const Noise &noise) {
  require_dim(noise, 3, "GPS factor");
  require_finite(to_eigen(position), "GPS position");
  inner.emplace_shared<gtsam::GPSFactor>(key, to_eigen(position), noise.model);
}

void Graph::add_gps_lever_arm(std::uint64_t key, const Vec3 &position, const Vec3 &lever_arm,
                              const Noise &noise) {
  require_dim(noise, 3, "lever-arm GPS factor");
  require_finite(to_eigen(position), "GPS position");
  require_finite(to_eigen(lever_arm), "GPS lever arm");
  inner.emplace_shared<GpsLeverArmFactor>(key, to_eigen(position), to_eigen(lever_arm), noise.model);
}

void Graph::add_gps_preintegrated(std::uint64_t pose_i, std::uint64_t velocity_i,
                                  std::uint64_t bias_i, const Preintegrated &pim,
                                  const Vec3 &position, const Vec3 &lever_arm, const Noise &noise) {
  require_dim(noise, 3, "preintegrated GPS factor");
  require_finite(to_eigen(position), "GPS position");
  require_finite(to_eigen(lever_arm), "GPS lever arm");
  inner.emplace_shared<PreintegratedGpsFactor>(pose_i, velocity_i, bias_i, pim.motion(),
                                               to_eigen(position), to_eigen(lever_arm),
                                               noise.model);
}

void Graph::add_gps_antenna(std::uint64_t pose_i, std::uint64_t velocity_i, std::uint64_t bias_i,
                            const GnssCalibrationKeys &calibration, const Preintegrated &pim,
                            const Vec3 &position, const Vec3 &lever_arm,
                            const Vec3 &angular_velocity, const Noise &noise) {
  require_dim(noise, 3, "GPS antenna factor");
  require_finite(to_eigen(position), "GPS position");
  require_finite(to_eigen(lever_arm), "GPS lever arm");
  require_finite(to_eigen(angular_velocity), "angular velocity");
  GpsAntennaFactor::Calibration keys;
  if (calibration.with_time_offset) keys.time_offset = gtsam::Key(calibration.time_offset);
  if (calibration.with_lever_arm) keys.lever_arm = gtsam::Key(calibration.lever_arm);
  inner.emplace_shared<GpsAntennaFactor>(pose_i, velocity_i, bias_i, keys, pim.motion(),
                                         to_eigen(position), to_eigen(lever_arm),
                                         to_eigen(angular_velocity), noise.model);
}

void Graph::add_attitude(std::uint64_t key, const Vec3 &nav_direction, const Vec3 &body_direction,
                         const Noise &noise) {
  require_dim(noise, 2, "attitude factor");
  inner.emplace_shared<gtsam::Pose3AttitudeFactor>(key, gtsam::Unit3(to_eigen(nav_direction)),
                                                   noise.model,
                                                   gtsam::Unit3(to_eigen(body_direction)));
}

void Graph::add_heading(std::uint64_t key, double yaw, const Noise &noise) {
  require_dim(noise, 2, "heading factor");
  if (!std::isfinite(yaw)) throw std::invalid_argument("heading is not finite");
  inner.emplace_shared<HeadingFactor>(key, yaw, noise.model);
}

void Graph::add_biased_heading(std::uint64_t pose_key, std::uint64_t bias_key, double yaw,
                               const Noise &noise) {
  require_dim(noise, 2, "biased heading factor");
  if (!std::isfinite(yaw)) throw std::invalid_argument("heading is not finite");
  inner.emplace_shared<BiasedHeadingFactor>(pose_key, bias_key, yaw, noise.model);
}

void Graph::add_non_holonomic(std::uint64_t pose_key, std::uint64_t velocity_key, const Noise &noise) {
  require_dim(noise, 2, "non-holonomic factor");
  inner.emplace_shared<NonHolonomicFactor>(pose_key, velocity_key, noise.model);
}

void Graph::add_non_holonomic_slip(std::uint64_t pose_key, std::uint64_t velocity_key,
                                   std::uint64_t travel_key, double lateral_force,
                                   const Noise &noise) {
  require_dim(noise, 2, "non-holonomic slip factor");
  if (!std::isfinite(lateral_force))
    throw std::invalid_argument("non-holonomic slip factor: lateral force is not finite");
  inner.emplace_shared<NonHolonomicSlipFactor>(pose_key, velocity_key, travel_key, lateral_force,
                                               noise.model);
}

void Graph::add_wheel_odometry(std::uint64_t pose_i, std::uint64_t pose_j, std::uint64_t scale_key,
                               double distance, const Noise &noise) {
  require_dim(noise, 1, "wheel odometry factor");
  if (!std::isfinite(distance))
    throw std::invalid_argument("wheel odometry factor: distance is not finite");
  inner.emplace_shared<WheelOdometryFactor>(pose_i, pose_j, scale_key, distance, noise.model);
}

void Graph::add_bearing_range(std::uint64_t pose_key, std::uint64_t landmark_key, const Vec3 &bearing,
                              double range, const Noise &noise) {
  require_dim(noise, 3, "bearing-range factor");
  if (!(range > 0) || !std::isfinite(range))
    throw std::invalid_argument("bearing-range factor: range must be positive and finite");
  inner.emplace_shared<gtsam::BearingRangeFactor<gtsam::Pose3, gtsam::Point3>>(
      pose_key, landmark_key, gtsam::Unit3(to_eigen(bearing)), range, noise.model);
}

void Graph::add_camera_observation(std::uint64_t pose_key, std::uint64_t landmark_key,
                                   const CameraCalibrationKeys &calibration,
                                   const CameraObservation &observation, const Noise &noise) {
  require_dim(noise, 3, "camera observation factor");
  if (!(observation.range > 0) || !std::isfinite(observation.range))
    throw std::invalid_argument("camera observation factor: range must be positive and finite");
  require_finite(to_eigen(observation.bearing), "bearing");
  require_finite(to_eigen(observation.angular_velocity), "angular velocity");
  require_finite(to_eigen(observation.stamp_position), "stamp position");
  require_finite(to_eigen(observation.camera_centre), "camera centre");
  require_finite(to_eigen(observation.stamp_rotation), "stamp rotation");
  if (!std::isfinite(observation.elapsed))
    throw std::invalid_argument("camera observation factor: elapsed time is not finite");
  if (calibration.with_clock_drift && !calibration.with_time_offset)
    throw std::invalid_argument("camera observation factor: a clock drift needs the time offset");
  CameraObservationFactor::Calibration keys;
  if (calibration.with_time_offset)
    keys.time_offset = std::make_pair(gtsam::Key(calibration.velocity), gtsam::Key(calibration.time_offset));
  if (calibration.with_clock_drift) keys.clock_drift = gtsam::Key(calibration.clock_drift);
  if (calibration.with_mount_translation)
    keys.mount_translation = gtsam::Key(calibration.mount_translation);
  if (calibration.with_mount_rotation) keys.mount_rotation = gtsam::Key(calibration.mount_rotation);
  if (calibration.with_depth_scale) keys.depth_scale = gtsam::Key(calibration.depth_scale);
  const CameraObservationFactor::Seen seen{
      gtsam::Unit3(to_eigen(observation.bearing)), observation.range,
      to_eigen(observation.angular_velocity), to_eigen(observation.stamp_position),
      to_eigen(observation.camera_centre), gtsam::Rot3::Expmap(to_eigen(observation.stamp_rotation)),
      observation.elapsed};
  inner.emplace_shared<CameraObservationFactor>(pose_key, landmark_key, keys, seen, noise.model);
}

void Graph::add_imu(std::uint64_t pose_i, std::uint64_t velocity_i, std::uint64_t pose_j,
                    std::uint64_t velocity_j, std::uint64_t bias_i, const Preintegrated &pim) {
  if (!pim.plain_) throw std::invalid_argument("ImuFactor needs a non-combined preintegration");
  inner.emplace_shared<gtsam::ImuFactor>(pose_i, velocity_i, pose_j, velocity_j, bias_i, *pim.plain_);
}

void Graph::add_combined_imu(std::uint64_t pose_i, std::uint64_t velocity_i, std::uint64_t pose_j,
                             std::uint64_t velocity_j, std::uint64_t bias_i, std::uint64_t bias_j,
                             const Preintegrated &pim) {
  if (!pim.combined_) throw std::invalid_argument("CombinedImuFactor needs a combined preintegration");
  inner.emplace_shared<gtsam::CombinedImuFactor>(pose_i, velocity_i, pose_j, velocity_j, bias_i,
                                                 bias_j, *pim.combined_);
}

// ------------------------------------------------------------------------------------ solvers

std::unique_ptr<Isam> new_isam(const IsamParams &params) {
  gtsam::ISAM2Params p;
  if (params.type_thresholds.empty()) {
    p.relinearizeThreshold = params.relinearize_threshold;
  } else {
    // Every variable type needs an entry: Isam::update refuses a new variable without one.
    gtsam::FastMap<char, gtsam::Vector> thresholds;
    for (const auto &t : params.type_thresholds) {
      gtsam::Vector v(t.threshold.size());
      for (std::size_t i = 0; i < t.threshold.size(); ++i) v(i) = t.threshold[i];
      thresholds[static_cast<char>(t.symbol)] = v;
    }
    p.relinearizeThreshold = thresholds;
  }
  p.relinearizeSkip = params.relinearize_skip;
  p.enableRelinearization = params.enable_relinearization;
  p.factorization = params.use_qr ? gtsam::ISAM2Params::QR : gtsam::ISAM2Params::CHOLESKY;
  return std::make_unique<Isam>(p);
}

void Isam::update(const Graph &factors, const Values &values) {
  // GTSAM 4.1.1 looks a variable's type up in a per-type threshold map without checking that it
  // is there (undefined behaviour): refuse a new variable whose type has no entry of its size.
  using Thresholds = gtsam::FastMap<char, gtsam::Vector>;
  if (const auto *thresholds = boost::get<Thresholds>(&inner.params().relinearizeThreshold)) {
    for (const auto &kv : values.inner) {
      const char chr = gtsam::Symbol(kv.key).chr();
      const auto it = thresholds->find(chr);
      if (it == thresholds->end() || static_cast<std::size_t>(it->second.size()) != kv.value.dim())
        throw std::invalid_argument(std::string("no relinearisation threshold of dimension ") +
                                    std::to_string(kv.value.dim()) + " for variables '" + chr +
                                    "' (" + gtsam::DefaultKeyFormatter(kv.key) + ")");
    }
  }
  inner.update(factors.inner, values.inner);
}
void Isam::update_again() { inner.update(); }
std::unique_ptr<Values> Isam::estimate() const {
  return std::make_unique<Values>(inner.calculateEstimate());
}
// calculateEstimate<T> throws std::out_of_range for a key the smoother lacks, and
// ValuesIncorrectType for a variable of another type.
Pose3 Isam::estimate_pose(std::uint64_t key) const {
  return from_gtsam(inner.calculateEstimate<gtsam::Pose3>(key));
}
Vec3 Isam::estimate_vector3(std::uint64_t key) const {
  return to_vec3(inner.calculateEstimate<Vector3>(key));
}
Bias Isam::estimate_bias(std::uint64_t key) const {
  return from_gtsam(inner.calculateEstimate<gtsam::imuBias::ConstantBias>(key));
}
double Isam::estimate_scalar(std::uint64_t key) const {
  return inner.calculateEstimate<double>(key);
}
rust::Vec<double> Isam::marginal_covariance(std::uint64_t key) const {
  return to_row_major(inner.marginalCovariance(key));
}
std::unique_ptr<Graph> Isam::factors() const {
  gtsam::NonlinearFactorGraph graph;
  // The Bayes tree keeps removed factors as null slots; a batch solve wants only real ones.
  for (const auto &factor : inner.getFactorsUnsafe())
    if (factor) graph.push_back(factor);
  return std::make_unique<Graph>(std::move(graph));
}

std::unique_ptr<Marginals> new_marginals(const Graph &graph, const Values &values) {
  return std::make_unique<Marginals>(graph.inner, values.inner);
}
rust::Vec<double> Marginals::covariance(std::uint64_t key) const {
  return to_row_major(inner.marginalCovariance(key));
}

std::unique_ptr<Values> levenberg_marquardt(const Graph &graph, const Values &initial,
                                            const LmParams &params) {
  gtsam::LevenbergMarquardtParams p;
  p.maxIterations = static_cast<std::size_t>(params.max_iterations);
  p.relativeErrorTol = params.relative_error_tol;
  p.absoluteErrorTol = params.absolute_error_tol;
  gtsam::LevenbergMarquardtOptimizer optimizer(graph.inner, initial.inner, p);
  return std::make_unique<Values>(optimizer.optimize());
}

// -------------------------------------------------------------------- bearing-range helpers

BearingRange bearing_range_from_point(const Vec3 &point, rust::Slice<const double> covariance,
                                      double eigenvalue_floor) {
  const Vector3 p = to_eigen(point);
  require_finite(p, "landmark point");
  const double r = p.norm();
  if (!(r > 1e-9)) throw std::invalid_argument("landmark point is at the sensor origin");
  if (covariance.size() != 9) throw std::invalid_argument("point covariance must be 3x3");
  const Matrix sigma_xyz = square_from(covariance, "point covariance");
  const Vector3 u = p / r;
  // B must be the basis GTSAM's Unit3 uses for its local coordinates, or the covariance would
  // be expressed in a different tangent frame from the factor's error.
  const gtsam::Matrix32 B = gtsam::Unit3(u).basis();
  gtsam::Matrix3 J;
  J.topRows<2>() = B.transpose() * (Matrix3::Identity() - u * u.transpose()) / r;
  J.row(2) = u.transpose();
  Matrix3 sigma_br = J * sigma_xyz * J.transpose();
  sigma_br = (0.5 * (sigma_br + sigma_br.transpose())).eval();  // eval: A = A + Aᵀ aliases
  // Regularise: lift every eigenvalue to at least the floor, so the model is positive definite.
  Eigen::SelfAdjointEigenSolver<Matrix3> eig(sigma_br);
  const Vector3 lifted = eig.eigenvalues().cwiseMax(eigenvalue_floor);
  sigma_br = eig.eigenvectors() * lifted.asDiagonal() * eig.eigenvectors().transpose();
  sigma_br = (0.5 * (sigma_br + sigma_br.transpose())).eval();  // exactly symmetric after the round trip
  return BearingRange{to_vec3(u), r, to_array9(sigma_br)};
}

rust::Vec<double> bearing_local_coordinates(const Vec3 &reference, const Vec3 &other) {
  return to_row_major(gtsam::Unit3(to_eigen(reference)).localCoordinates(gtsam::Unit3(to_eigen(other))));
}

std::uint64_t symbol(std::uint8_t chr, std::uint64_t index) {
  return gtsam::Symbol(static_cast<unsigned char>(chr), index).key();
}

rust::String gtsam_version() { return rust::String(GTSAM_VERSION_STRING); }

}  // namespace vinept_gtsam
