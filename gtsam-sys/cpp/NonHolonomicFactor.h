// A ground rover does not slide sideways nor move along its vertical axis: this soft factor
// penalises the body-frame lateral and vertical velocity of a (Pose3, velocity) pair.
//
//     v_b = R^T v_n,      e = [v_b.y, v_b.z]        (body x forward, y left, z up)
//
// Wheels do slip on wet grass and the rover does bounce on ruts, so callers wrap the noise model
// in a Huber kernel: a large violation is down-weighted instead of pulling the trajectory.
#pragma once

#include <gtsam/geometry/Pose3.h>
#include <gtsam/nonlinear/NonlinearFactor.h>

namespace vinept_gtsam {

class NonHolonomicFactor : public gtsam::NoiseModelFactor2<gtsam::Pose3, gtsam::Vector3> {
 public:
  NonHolonomicFactor(gtsam::Key pose, gtsam::Key velocity, const gtsam::SharedNoiseModel &model)
      : gtsam::NoiseModelFactor2<gtsam::Pose3, gtsam::Vector3>(model, pose, velocity) {}

  gtsam::NonlinearFactor::shared_ptr clone() const override {
    return gtsam::NonlinearFactor::shared_ptr(new NonHolonomicFactor(*this));
  }

  gtsam::Vector evaluateError(const gtsam::Pose3 &pose, const gtsam::Vector3 &velocity,
                              boost::optional<gtsam::Matrix &> H_pose = boost::none,
                              boost::optional<gtsam::Matrix &> H_velocity = boost::none) const override {
    const gtsam::Matrix3 Rt = pose.rotation().matrix().transpose();
    const gtsam::Vector3 body = Rt * velocity;
    if (H_pose) {
      // (R Exp(omega))^T v = Exp(-omega) v_b ~ v_b + [v_b]_x omega.
      gtsam::Matrix J = gtsam::Matrix::Zero(2, 6);
      J.block<2, 3>(0, 0) = gtsam::skewSymmetric(body).bottomRows<2>();
      *H_pose = J;
    }
    if (H_velocity) *H_velocity = Rt.bottomRows<2>();
    return body.tail<2>();
  }
};

}  // namespace vinept_gtsam
