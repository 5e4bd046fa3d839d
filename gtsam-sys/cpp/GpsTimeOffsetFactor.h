// A GPS fix whose stamp is late by an unknown time offset τ: many drivers stamp a fix when its
// message arrives, 50-100 ms after the epoch it measured, and at a rover's 1 m/s that puts every
// fix 5-10 cm behind along the track. The fix is placed, like PreintegratedGpsFactor, through the
// IMU motion preintegrated from keyframe i to its stamp (none for a fix at keyframe i), and the
// antenna is taken back τ along its own velocity:
//
//     x_t = predict(x_i, b_i; Δ_it)
//     e   = p_t + R_t l - τ (v_t + R_t (ω × l)) - p_m
//         = p_t + R_t (l - τ ω × l) - τ v_t - p_m          (3-vector, metres)
//
// ω is the body's angular rate at the stamp (the gyroscope's, a constant of the factor); over τ,
// a tenth of a second, velocity and rate are taken as constant. τ is one scalar variable shared by
// every fix; it is observable where the velocity changes (turns, starts and stops): along a
// straight row at constant speed it is one with an along-track offset of the whole trajectory.
#pragma once

#include <gtsam/nonlinear/NonlinearFactor.h>

#include "gtsam-sys/cpp/PreintegratedPrediction.h"

namespace vinept_gtsam {

class GpsTimeOffsetFactor
    : public gtsam::NoiseModelFactor4<gtsam::Pose3, gtsam::Vector3, gtsam::imuBias::ConstantBias,
                                      double> {
 public:
  GpsTimeOffsetFactor(gtsam::Key pose_i, gtsam::Key velocity_i, gtsam::Key bias_i,
                      gtsam::Key time_offset, const gtsam::PreintegratedImuMeasurements &pim,
                      const gtsam::Point3 &measured, const gtsam::Point3 &lever_arm,
                      const gtsam::Vector3 &angular_velocity, const gtsam::SharedNoiseModel &model)
      : gtsam::NoiseModelFactor4<gtsam::Pose3, gtsam::Vector3, gtsam::imuBias::ConstantBias,
                                 double>(model, pose_i, velocity_i, bias_i, time_offset),
        pim_(pim),
        measured_(measured),
        lever_arm_(lever_arm),
        arm_velocity_(angular_velocity.cross(lever_arm)) {}

  gtsam::NonlinearFactor::shared_ptr clone() const override {
    return gtsam::NonlinearFactor::shared_ptr(new GpsTimeOffsetFactor(*this));
  }

  gtsam::Vector evaluateError(const gtsam::Pose3 &pose, const gtsam::Vector3 &velocity,
                              const gtsam::imuBias::ConstantBias &bias, const double &tau,
                              boost::optional<gtsam::Matrix &> H_pose = boost::none,
                              boost::optional<gtsam::Matrix &> H_velocity = boost::none,
                              boost::optional<gtsam::Matrix &> H_bias = boost::none,
                              boost::optional<gtsam::Matrix &> H_tau = boost::none) const override {
    const PreintegratedPrediction x_t = predict_through(pim_, pose, velocity, bias);
    gtsam::Matrix39 position_state, attitude_state, velocity_state;
    const gtsam::Point3 &p = x_t.state.position(position_state);
    const gtsam::Rot3 &R = x_t.state.attitude(attitude_state);
    const gtsam::Vector3 &v = x_t.state.velocity(velocity_state);
    gtsam::Matrix3 arm_rotation;
    const gtsam::Point3 arm = R.rotate(lever_arm_ - tau * arm_velocity_, arm_rotation);
    const gtsam::Matrix39 error_state =
        position_state + arm_rotation * attitude_state - tau * velocity_state;
    if (H_pose) *H_pose = error_state * x_t.pose;
    if (H_velocity) *H_velocity = error_state * x_t.velocity;
    if (H_bias) *H_bias = error_state * x_t.bias;
    if (H_tau) *H_tau = -(v + R.rotate(arm_velocity_));
    return p + arm - tau * v - measured_;
  }

  const gtsam::Point3 &measured() const { return measured_; }

 private:
  gtsam::PreintegratedImuMeasurements pim_;
  gtsam::Point3 measured_;
  gtsam::Point3 lever_arm_;
  gtsam::Vector3 arm_velocity_;  // ω × l, the antenna's velocity from the rotation, body frame
};

}  // namespace vinept_gtsam
