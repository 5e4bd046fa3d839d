// A GPS fix that comes between two keyframes, placed through the IMU motion preintegrated from
// the keyframe before it, i, to the fix's instant t. A receiver gives 5-10 fixes a second while
// keyframes are taken every half second; without this factor the fixes in between are lost, and
// a keyframe at every fix would multiply the graph.
//
//     x_t = predict(x_i, b_i; Δ_it)                   (the preintegration's prediction)
//     e   = R_t l + p_t - p_m                          (3-vector, metres)
//
// l is the antenna's lever arm in the body frame and p_m the measured ENU position; with Δ_it
// empty this is GpsLeverArmFactor on keyframe i. The factor holds a copy of the preintegration
// as it stood at t, so it constrains keyframe i's pose, velocity and bias. The preintegration's
// own uncertainty is not in the error: the caller adds its position block to the fix's
// covariance.
#pragma once

#include <gtsam/nonlinear/NonlinearFactor.h>

#include "gtsam-sys/cpp/PreintegratedPrediction.h"

namespace vinept_gtsam {

class PreintegratedGpsFactor
    : public gtsam::NoiseModelFactor3<gtsam::Pose3, gtsam::Vector3, gtsam::imuBias::ConstantBias> {
 public:
  PreintegratedGpsFactor(gtsam::Key pose_i, gtsam::Key velocity_i, gtsam::Key bias_i,
                         const gtsam::PreintegratedImuMeasurements &pim,
                         const gtsam::Point3 &measured, const gtsam::Point3 &lever_arm,
                         const gtsam::SharedNoiseModel &model)
      : gtsam::NoiseModelFactor3<gtsam::Pose3, gtsam::Vector3, gtsam::imuBias::ConstantBias>(
            model, pose_i, velocity_i, bias_i),
        pim_(pim),
        measured_(measured),
        lever_arm_(lever_arm) {}

  gtsam::NonlinearFactor::shared_ptr clone() const override {
    return gtsam::NonlinearFactor::shared_ptr(new PreintegratedGpsFactor(*this));
  }

  gtsam::Vector evaluateError(const gtsam::Pose3 &pose, const gtsam::Vector3 &velocity,
                              const gtsam::imuBias::ConstantBias &bias,
                              boost::optional<gtsam::Matrix &> H_pose = boost::none,
                              boost::optional<gtsam::Matrix &> H_velocity = boost::none,
                              boost::optional<gtsam::Matrix &> H_bias = boost::none) const override {
    const PreintegratedPrediction x_t = predict_through(pim_, pose, velocity, bias);
    gtsam::Matrix39 position_state, attitude_state;
    const gtsam::Point3 &p = x_t.state.position(position_state);
    const gtsam::Rot3 &R = x_t.state.attitude(attitude_state);
    gtsam::Matrix3 arm_rotation;
    const gtsam::Point3 arm = R.rotate(lever_arm_, arm_rotation);
    // de/dx_t, then down the chain to keyframe i's variables.
    const gtsam::Matrix39 error_state = position_state + arm_rotation * attitude_state;
    if (H_pose) *H_pose = error_state * x_t.pose;
    if (H_velocity) *H_velocity = error_state * x_t.velocity;
    if (H_bias) *H_bias = error_state * x_t.bias;
    return p + arm - measured_;
  }

  const gtsam::PreintegratedImuMeasurements &preintegrated() const { return pim_; }
  const gtsam::Point3 &measured() const { return measured_; }
  const gtsam::Point3 &lever_arm() const { return lever_arm_; }

 private:
  gtsam::PreintegratedImuMeasurements pim_;
  gtsam::Point3 measured_;
  gtsam::Point3 lever_arm_;
};

}  // namespace vinept_gtsam
