//! The bridge against GTSAM itself: every factor's Jacobians checked numerically, estimates
//! against hand-worked answers and GTSAM's own results, errors as values.

mod camera_observation;
mod covariance;
mod errors;
mod fusion;
mod gps_antenna;
mod gps_lever_arm;
mod imu_noise;
mod isam_estimate;
mod jacobians;
mod landmark;
mod preintegrated_gps;
mod random_motion;
mod relinearization;
mod robust;
