// Wheel odometry between two keyframes: the distance d the wheels rolled from keyframe i to
// keyframe j (the length of the odometry's own move), against the length of the graph's move of
// base_link. What the wheels say is off by a scale s, the ratio of the effective rolling radius to
// the one the driver assumes (tyre pressure, load, wear, the soil's give), so the factor holds it
// as a variable:
//
//     t = R_i^T (p_j - p_i),      e = |t|_eps - s |d|_eps,      |x|_eps = sqrt(x^2 + eps^2)
//
// Only the length, which no turn of the move changes: a factor on the move's component along x
// would let the graph explain wheels that report a little short by crabbing (the component falls
// with the cosine of the angle, at no first-order cost), and the direction across and up is the
// non-holonomic factor's; the yaw the gyroscope gives far better than a skid-steer's wheels. eps
// (1 mm) keeps the error smooth where the rover stands still; its share of a 5 cm move is 1e-4.
#pragma once

#include <cmath>

#include <gtsam/geometry/Pose3.h>
#include <gtsam/nonlinear/NonlinearFactor.h>

namespace vinept_gtsam {

class WheelOdometryFactor
    : public gtsam::NoiseModelFactor3<gtsam::Pose3, gtsam::Pose3, double> {
 public:
  static constexpr double kEpsilon = 1e-3;

  WheelOdometryFactor(gtsam::Key pose_i, gtsam::Key pose_j, gtsam::Key scale, double distance,
                      const gtsam::SharedNoiseModel &model)
      : gtsam::NoiseModelFactor3<gtsam::Pose3, gtsam::Pose3, double>(model, pose_i, pose_j,
                                                                     scale),
        rolled_(std::hypot(distance, kEpsilon)) {}

  gtsam::NonlinearFactor::shared_ptr clone() const override {
    return gtsam::NonlinearFactor::shared_ptr(new WheelOdometryFactor(*this));
  }

  gtsam::Vector evaluateError(const gtsam::Pose3 &pose_i, const gtsam::Pose3 &pose_j,
                              const double &scale,
                              boost::optional<gtsam::Matrix &> H_i = boost::none,
                              boost::optional<gtsam::Matrix &> H_j = boost::none,
                              boost::optional<gtsam::Matrix &> H_scale = boost::none) const override {
    const gtsam::Matrix3 Rt = pose_i.rotation().matrix().transpose();
    const gtsam::Vector3 t = Rt * (pose_j.translation() - pose_i.translation());
    const double length = std::sqrt(t.squaredNorm() + kEpsilon * kEpsilon);
    // d|t|/dt; turning either pose about its own origin leaves the length as it is.
    const Eigen::RowVector3d along = t.transpose() / length;
    if (H_i) {
      // p_i + R_i v moves t by -v.
      gtsam::Matrix J = gtsam::Matrix::Zero(1, 6);
      J.block<1, 3>(0, 3) = -along;
      *H_i = J;
    }
    if (H_j) {
      // p_j + R_j v moves t by R_i^T R_j v.
      gtsam::Matrix J = gtsam::Matrix::Zero(1, 6);
      J.block<1, 3>(0, 3) = along * Rt * pose_j.rotation().matrix();
      *H_j = J;
    }
    if (H_scale) *H_scale = gtsam::Matrix::Constant(1, 1, -rolled_);
    return gtsam::Vector1(length - scale * rolled_);
  }

 private:
  double rolled_;
};

}  // namespace vinept_gtsam
