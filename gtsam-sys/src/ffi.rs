//! The raw cxx bridge to `cpp/facade.h`. Everything here is wrapped by the safe API in the
//! sibling modules; matrices cross the bridge row-major.

#[cxx::bridge(namespace = "vinept_gtsam")]
pub(crate) mod bridge {
    #[derive(Clone, Copy, Debug, PartialEq)]
    struct Vec3 {
        x: f64,
        y: f64,
        z: f64,
    }

    /// Rotation row-major, then translation.
    #[derive(Clone, Copy, Debug, PartialEq)]
    struct Pose3 {
        rotation: [f64; 9],
        translation: [f64; 3],
    }

    #[derive(Clone, Copy, Debug, PartialEq)]
    struct Bias {
        accelerometer: [f64; 3],
        gyroscope: [f64; 3],
    }

    #[derive(Clone, Copy, Debug, PartialEq)]
    struct NavState {
        pose: Pose3,
        velocity: Vec3,
    }

    /// What a camera observation factor saw (see `cpp/CameraObservationFactor.h`).
    struct CameraObservation {
        bearing: Vec3,
        range: f64,
        angular_velocity: Vec3,
        stamp_position: Vec3,
        camera_centre: Vec3,
        stamp_rotation: Vec3,
        elapsed: f64,
    }

    /// The calibration variables a GPS antenna factor involves: each key counts only when its
    /// flag is set.
    struct GnssCalibrationKeys {
        time_offset: u64,
        lever_arm: u64,
        with_time_offset: bool,
        with_lever_arm: bool,
    }

    /// The calibration variables a camera observation factor involves: each key counts only
    /// when its flag is set (`velocity` goes with the time offset).
    struct CameraCalibrationKeys {
        velocity: u64,
        time_offset: u64,
        clock_drift: u64,
        mount_translation: u64,
        mount_rotation: u64,
        depth_scale: u64,
        with_time_offset: bool,
        with_clock_drift: bool,
        with_mount_translation: bool,
        with_mount_rotation: bool,
        with_depth_scale: bool,
    }

    struct ImuParams {
        gravity: f64,
        accelerometer_covariance: [f64; 9],
        gyroscope_covariance: [f64; 9],
        integration_covariance: [f64; 9],
        bias_accelerometer_covariance: [f64; 9],
        bias_gyroscope_covariance: [f64; 9],
        gyroscope_rate_covariance: f64,
        combined: bool,
    }

    struct IsamParams {
        relinearize_threshold: f64,
        /// Per variable type (empty: `relinearize_threshold` for all).
        type_thresholds: Vec<TypeThreshold>,
        relinearize_skip: i32,
        enable_relinearization: bool,
        use_qr: bool,
    }

    /// The relinearisation threshold of the variables whose key character is `symbol`, one
    /// value per tangent-space component.
    struct TypeThreshold {
        symbol: u8,
        threshold: Vec<f64>,
    }

    struct LmParams {
        max_iterations: u32,
        relative_error_tol: f64,
        absolute_error_tol: f64,
    }

    struct BearingRange {
        bearing: Vec3,
        range: f64,
        covariance: [f64; 9],
    }

    /// A factor's unwhitened error and its Jacobian blocks, one per key, row-major.
    struct Linearized {
        error: Vec<f64>,
        jacobians: Vec<f64>,
        columns: Vec<usize>,
    }

    unsafe extern "C++" {
        include!("gtsam-sys/cpp/facade.h");

        type Noise;
        type Values;
        type Preintegrated;
        type Graph;
        type Isam;
        type Marginals;

        fn new_noise_diagonal(sigmas: &[f64]) -> Result<UniquePtr<Noise>>;
        fn new_noise_covariance(covariance: &[f64]) -> Result<UniquePtr<Noise>>;
        fn new_noise_robust(base: &Noise, kernel: u8, k: f64) -> Result<UniquePtr<Noise>>;
        fn dim(self: &Noise) -> usize;

        fn new_values() -> UniquePtr<Values>;
        fn clone_values(values: &Values) -> UniquePtr<Values>;
        fn put_pose(self: Pin<&mut Values>, key: u64, pose: &Pose3, replace: bool) -> Result<()>;
        fn put_vector3(self: Pin<&mut Values>, key: u64, v: &Vec3, replace: bool) -> Result<()>;
        fn put_bias(self: Pin<&mut Values>, key: u64, bias: &Bias, replace: bool) -> Result<()>;
        fn put_scalar(self: Pin<&mut Values>, key: u64, value: f64, replace: bool) -> Result<()>;
        fn insert_all(self: Pin<&mut Values>, other: &Values) -> Result<()>;
        fn erase(self: Pin<&mut Values>, key: u64) -> Result<()>;
        fn pose(self: &Values, key: u64) -> Result<Pose3>;
        fn vector3(self: &Values, key: u64) -> Result<Vec3>;
        fn bias(self: &Values, key: u64) -> Result<Bias>;
        fn scalar(self: &Values, key: u64) -> Result<f64>;
        fn exists(self: &Values, key: u64) -> bool;
        fn size(self: &Values) -> usize;
        fn keys(self: &Values) -> Vec<u64>;
        fn retract(self: Pin<&mut Values>, key: u64, delta: &[f64]) -> Result<()>;

        fn new_preintegrated(params: &ImuParams, bias: &Bias) -> Result<UniquePtr<Preintegrated>>;
        fn integrate(
            self: Pin<&mut Preintegrated>,
            acceleration: &Vec3,
            angular_velocity: &Vec3,
            dt: f64,
        ) -> Result<()>;
        fn reset(self: Pin<&mut Preintegrated>, bias: &Bias);
        fn delta_t(self: &Preintegrated) -> f64;
        fn predict(self: &Preintegrated, state: &NavState, bias: &Bias) -> Result<NavState>;
        fn covariance(self: &Preintegrated) -> Vec<f64>;

        fn new_graph() -> UniquePtr<Graph>;
        fn size(self: &Graph) -> usize;
        fn clear(self: Pin<&mut Graph>);
        fn add_graph(self: Pin<&mut Graph>, other: &Graph);
        fn error(self: &Graph, values: &Values) -> Result<f64>;
        fn linearize_factor(self: &Graph, index: usize, values: &Values) -> Result<Linearized>;
        fn add_prior_pose(
            self: Pin<&mut Graph>,
            key: u64,
            pose: &Pose3,
            noise: &Noise,
        ) -> Result<()>;
        fn add_prior_vector3(
            self: Pin<&mut Graph>,
            key: u64,
            v: &Vec3,
            noise: &Noise,
        ) -> Result<()>;
        fn add_prior_bias(
            self: Pin<&mut Graph>,
            key: u64,
            bias: &Bias,
            noise: &Noise,
        ) -> Result<()>;
        fn add_prior_scalar(
            self: Pin<&mut Graph>,
            key: u64,
            value: f64,
            noise: &Noise,
        ) -> Result<()>;
        fn add_between_bias(
            self: Pin<&mut Graph>,
            key1: u64,
            key2: u64,
            noise: &Noise,
        ) -> Result<()>;
        fn add_between_scalar(
            self: Pin<&mut Graph>,
            key1: u64,
            key2: u64,
            noise: &Noise,
        ) -> Result<()>;
        fn add_between_point3(
            self: Pin<&mut Graph>,
            key1: u64,
            key2: u64,
            displacement: &Vec3,
            noise: &Noise,
        ) -> Result<()>;
        fn add_gps(self: Pin<&mut Graph>, key: u64, position: &Vec3, noise: &Noise) -> Result<()>;
        fn add_gps_lever_arm(
            self: Pin<&mut Graph>,
            key: u64,
            position: &Vec3,
            lever_arm: &Vec3,
            noise: &Noise,
        ) -> Result<()>;
        #[allow(clippy::too_many_arguments)]
        fn add_gps_preintegrated(
            self: Pin<&mut Graph>,
            pose_i: u64,
            velocity_i: u64,
            bias_i: u64,
            pim: &Preintegrated,
            position: &Vec3,
            lever_arm: &Vec3,
            noise: &Noise,
        ) -> Result<()>;
        #[allow(clippy::too_many_arguments)]
        fn add_gps_antenna(
            self: Pin<&mut Graph>,
            pose_i: u64,
            velocity_i: u64,
            bias_i: u64,
            calibration: &GnssCalibrationKeys,
            pim: &Preintegrated,
            position: &Vec3,
            lever_arm: &Vec3,
            angular_velocity: &Vec3,
            noise: &Noise,
        ) -> Result<()>;
        fn add_attitude(
            self: Pin<&mut Graph>,
            key: u64,
            nav_direction: &Vec3,
            body_direction: &Vec3,
            noise: &Noise,
        ) -> Result<()>;
        fn add_heading(self: Pin<&mut Graph>, key: u64, yaw: f64, noise: &Noise) -> Result<()>;
        fn add_biased_heading(
            self: Pin<&mut Graph>,
            pose_key: u64,
            bias_key: u64,
            yaw: f64,
            noise: &Noise,
        ) -> Result<()>;
        fn add_non_holonomic(
            self: Pin<&mut Graph>,
            pose_key: u64,
            velocity_key: u64,
            noise: &Noise,
        ) -> Result<()>;
        fn add_non_holonomic_slip(
            self: Pin<&mut Graph>,
            pose_key: u64,
            velocity_key: u64,
            travel_key: u64,
            lateral_force: f64,
            noise: &Noise,
        ) -> Result<()>;
        fn add_wheel_odometry(
            self: Pin<&mut Graph>,
            pose_i: u64,
            pose_j: u64,
            scale_key: u64,
            distance: f64,
            noise: &Noise,
        ) -> Result<()>;
        fn add_bearing_range(
            self: Pin<&mut Graph>,
            pose_key: u64,
            landmark_key: u64,
            bearing: &Vec3,
            range: f64,
            noise: &Noise,
        ) -> Result<()>;
        fn add_camera_observation(
            self: Pin<&mut Graph>,
            pose_key: u64,
            landmark_key: u64,
            calibration: &CameraCalibrationKeys,
            observation: &CameraObservation,
            noise: &Noise,
        ) -> Result<()>;
        #[allow(clippy::too_many_arguments)]
        fn add_imu(
            self: Pin<&mut Graph>,
            pose_i: u64,
            velocity_i: u64,
            pose_j: u64,
            velocity_j: u64,
            bias_i: u64,
            pim: &Preintegrated,
        ) -> Result<()>;
        #[allow(clippy::too_many_arguments)]
        fn add_combined_imu(
            self: Pin<&mut Graph>,
            pose_i: u64,
            velocity_i: u64,
            pose_j: u64,
            velocity_j: u64,
            bias_i: u64,
            bias_j: u64,
            pim: &Preintegrated,
        ) -> Result<()>;

        fn new_isam(params: &IsamParams) -> UniquePtr<Isam>;
        fn update(self: Pin<&mut Isam>, factors: &Graph, values: &Values) -> Result<()>;
        fn update_again(self: Pin<&mut Isam>) -> Result<()>;
        fn estimate(self: &Isam) -> Result<UniquePtr<Values>>;
        fn estimate_pose(self: &Isam, key: u64) -> Result<Pose3>;
        fn estimate_vector3(self: &Isam, key: u64) -> Result<Vec3>;
        fn estimate_bias(self: &Isam, key: u64) -> Result<Bias>;
        fn estimate_scalar(self: &Isam, key: u64) -> Result<f64>;
        fn marginal_covariance(self: &Isam, key: u64) -> Result<Vec<f64>>;
        fn factors(self: &Isam) -> UniquePtr<Graph>;

        fn new_marginals(graph: &Graph, values: &Values) -> Result<UniquePtr<Marginals>>;
        fn covariance(self: &Marginals, key: u64) -> Result<Vec<f64>>;
        fn levenberg_marquardt(
            graph: &Graph,
            initial: &Values,
            params: &LmParams,
        ) -> Result<UniquePtr<Values>>;

        fn bearing_range_from_point(
            point: &Vec3,
            covariance: &[f64],
            eigenvalue_floor: f64,
        ) -> Result<BearingRange>;
        fn bearing_local_coordinates(reference: &Vec3, other: &Vec3) -> Result<Vec<f64>>;
        // Only the key-layout test calls it: `Key` builds symbols in Rust, checked against it.
        #[allow(dead_code)]
        fn symbol(chr: u8, index: u64) -> u64;
        fn gtsam_version() -> String;
    }
}
