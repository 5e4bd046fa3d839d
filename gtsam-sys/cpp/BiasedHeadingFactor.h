// The heading factor of an AHRS whose heading is off by a bias b (radians, counter-clockwise):
// the magnetometer it follows is bent by hard and soft iron, the motors and steel posts, so its
// error depends on where the rover heads and changes as it turns. The measured direction is the
// body's turned by b:
//
//     e(T, b) = Rot2(b) normalise([R00, R10]) - [cos yaw_m, sin yaw_m]        (2-vector)
//
// b is a variable of its own (per keyframe, as a random walk between them); with b = 0 this is
// HeadingFactor.
#pragma once

#include <gtsam/geometry/Pose3.h>
#include <gtsam/nonlinear/NonlinearFactor.h>

#include <cmath>

#include "gtsam-sys/cpp/HeadingFactor.h"

namespace vinept_gtsam {

class BiasedHeadingFactor : public gtsam::NoiseModelFactor2<gtsam::Pose3, double> {
 public:
  BiasedHeadingFactor(gtsam::Key pose, gtsam::Key bias, double measured_yaw,
                      const gtsam::SharedNoiseModel &model)
      : gtsam::NoiseModelFactor2<gtsam::Pose3, double>(model, pose, bias),
        measured_(std::cos(measured_yaw), std::sin(measured_yaw)) {}

  gtsam::NonlinearFactor::shared_ptr clone() const override {
    return gtsam::NonlinearFactor::shared_ptr(new BiasedHeadingFactor(*this));
  }

  gtsam::Vector evaluateError(const gtsam::Pose3 &pose, const double &bias,
                              boost::optional<gtsam::Matrix &> H_pose = boost::none,
                              boost::optional<gtsam::Matrix &> H_bias = boost::none) const override {
    gtsam::Matrix26 u_pose;
    const gtsam::Vector2 u = horizontal_forward(pose, H_pose ? &u_pose : nullptr);
    const double c = std::cos(bias), s = std::sin(bias);
    gtsam::Matrix2 turn;
    turn << c, -s, s, c;
    const gtsam::Vector2 turned = turn * u;
    if (H_pose) *H_pose = turn * u_pose;
    // d (Rot2(b) u) / d b = Rot2(b + π/2) u: the turned direction's perpendicular.
    if (H_bias) *H_bias = (gtsam::Matrix(2, 1) << -turned.y(), turned.x()).finished();
    return turned - measured_;
  }

 private:
  gtsam::Vector2 measured_;
};

}  // namespace vinept_gtsam
