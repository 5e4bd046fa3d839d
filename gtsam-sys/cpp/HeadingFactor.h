// Absolute heading of a Pose3 from a magnetometer or an AHRS, without an angle difference.
//
// The residual compares the horizontal direction of the body's forward axis (first column of the
// rotation matrix, projected on the ENU east–north plane and normalised) with the measured
// direction [cos yaw, sin yaw]:
//
//     e(T) = normalise([R00, R10]) - [cos yaw_m, sin yaw_m]        (2-vector)
//
// It is smooth everywhere but when the forward axis is vertical, never wraps at ±π, and its
// squared norm 2 - 2 cos(yaw - yaw_m) has a single minimum (a scalar sin(yaw - yaw_m) would also
// vanish at the opposite heading). Normalising the projection keeps pitch out of the residual.
// Yaw is ENU: 0 along east, counter-clockwise positive, body x forward (REP-103).
#pragma once

#include <gtsam/geometry/Pose3.h>
#include <gtsam/nonlinear/NonlinearFactor.h>

#include <algorithm>
#include <cmath>

namespace vinept_gtsam {

// The horizontal direction of the body's forward axis, u = normalise([R00, R10]), and its
// Jacobian with respect to the pose.
inline gtsam::Vector2 horizontal_forward(const gtsam::Pose3 &pose,
                                         gtsam::OptionalJacobian<2, 6> H = boost::none) {
  const gtsam::Matrix3 R = pose.rotation().matrix();
  const gtsam::Vector3 forward = R.col(0);
  const double norm = std::max(std::hypot(forward.x(), forward.y()), 1e-9);
  const gtsam::Vector2 u = forward.head<2>() / norm;
  if (H) {
    // d u / d forward_xy = (I - u u^T) / |forward_xy|; d forward / d omega = -R [e_x]_x for the
    // right perturbation R Exp(omega) GTSAM uses; translation does not enter.
    const gtsam::Matrix2 du_dxy = (gtsam::Matrix2::Identity() - u * u.transpose()) / norm;
    const gtsam::Matrix3 dforward_domega = -R * gtsam::skewSymmetric(1.0, 0.0, 0.0);
    H->setZero();
    H->block<2, 3>(0, 0) = du_dxy * dforward_domega.topRows<2>();
  }
  return u;
}

class HeadingFactor : public gtsam::NoiseModelFactor1<gtsam::Pose3> {
 public:
  HeadingFactor(gtsam::Key pose, double measured_yaw, const gtsam::SharedNoiseModel &model)
      : gtsam::NoiseModelFactor1<gtsam::Pose3>(model, pose),
        measured_(std::cos(measured_yaw), std::sin(measured_yaw)) {}

  gtsam::NonlinearFactor::shared_ptr clone() const override {
    return gtsam::NonlinearFactor::shared_ptr(new HeadingFactor(*this));
  }

  gtsam::Vector evaluateError(const gtsam::Pose3 &pose,
                              boost::optional<gtsam::Matrix &> H = boost::none) const override {
    gtsam::Matrix26 u_pose;
    const gtsam::Vector2 u = horizontal_forward(pose, H ? &u_pose : nullptr);
    if (H) *H = u_pose;
    return u - measured_;
  }

  const gtsam::Vector2 &measured() const { return measured_; }

 private:
  gtsam::Vector2 measured_;
};

}  // namespace vinept_gtsam
