// The state at an instant after keyframe i, predicted through the IMU motion preintegrated from
// i to that instant, with its Jacobians with respect to keyframe i's pose, velocity and bias:
// the chain the factors that place a measurement between keyframes share.
#pragma once

#include <gtsam/geometry/Pose3.h>
#include <gtsam/navigation/ImuBias.h>
#include <gtsam/navigation/ImuFactor.h>
#include <gtsam/navigation/NavState.h>

namespace vinept_gtsam {

struct PreintegratedPrediction {
  gtsam::NavState state;
  // d state / d (pose_i, velocity_i, bias_i), on the NavState's tangent space.
  gtsam::Matrix96 pose;
  gtsam::Matrix93 velocity;
  gtsam::Matrix96 bias;
};

inline PreintegratedPrediction predict_through(const gtsam::PreintegratedImuMeasurements &pim,
                                               const gtsam::Pose3 &pose,
                                               const gtsam::Vector3 &velocity,
                                               const gtsam::imuBias::ConstantBias &bias) {
  gtsam::Matrix96 state_pose;
  gtsam::Matrix93 state_velocity;
  const gtsam::NavState x_i =
      gtsam::NavState::FromPoseVelocity(pose, velocity, state_pose, state_velocity);
  gtsam::Matrix9 predicted_state;
  PreintegratedPrediction out;
  out.state = pim.predict(x_i, bias, predicted_state, out.bias);
  out.pose = predicted_state * state_pose;
  out.velocity = predicted_state * state_velocity;
  return out;
}

}  // namespace vinept_gtsam
