use std::fmt;

/// A GTSAM variable key, built like `gtsam::Symbol`: a character in the top byte, an index in
/// the lower 56 bits. The paper's variables are `x` poses, `v` velocities, `b` IMU biases and
/// `l` landmarks; online calibration adds `t` time offsets, `m` mount translations, `r` mount
/// rotations, `d` depth scales, `h` heading biases, `n` the non-holonomic direction of travel,
/// `w` wheel scales and `c` clock drifts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Key(pub u64);

const INDEX_BITS: u32 = 56;
const INDEX_MASK: u64 = (1 << INDEX_BITS) - 1;

impl Key {
    /// The key of variable `index` of kind `chr`, an ASCII letter as `gtsam::Symbol` takes
    /// (one byte). An index beyond 56 bits has no key: that many keyframes would take a
    /// century of 30 Hz frames, so it is a programming error, not an input.
    pub const fn symbol(chr: u8, index: u64) -> Key {
        assert!(index <= INDEX_MASK, "a key index beyond 56 bits");
        Key(((chr as u64) << INDEX_BITS) | index)
    }
    /// `X(k)`: the robot pose T_k at keyframe k.
    pub const fn pose(k: u64) -> Key {
        Key::symbol(b'x', k)
    }
    /// `V(k)`: the robot velocity v_k (navigation frame) at keyframe k.
    pub const fn velocity(k: u64) -> Key {
        Key::symbol(b'v', k)
    }
    /// `B(k)`: the IMU bias at keyframe k.
    pub const fn bias(k: u64) -> Key {
        Key::symbol(b'b', k)
    }
    /// `L(j)`: landmark j.
    pub const fn landmark(j: u64) -> Key {
        Key::symbol(b'l', j)
    }
    /// `T(s)`: the time offset of sensor `s`'s stamps (a scalar, seconds).
    pub const fn time_offset(s: u64) -> Key {
        Key::symbol(b't', s)
    }
    /// `C(s)`: the drift of sensor `s`'s clock, its time offset's growth per second (a scalar).
    pub const fn clock_drift(s: u64) -> Key {
        Key::symbol(b'c', s)
    }
    /// `H(k)`: the AHRS heading's bias at keyframe k (a scalar, rad).
    pub const fn heading_bias(k: u64) -> Key {
        Key::symbol(b'h', k)
    }
    /// `M(s)`: where sensor `s` truly sits from its nominal mount, in base_link (a Vector3, m).
    pub const fn mount_translation(s: u64) -> Key {
        Key::symbol(b'm', s)
    }
    /// `R(s)`: how sensor `s`'s mount is rotated from its nominal one (a rotation vector).
    pub const fn mount_rotation(s: u64) -> Key {
        Key::symbol(b'r', s)
    }
    /// `D(s)`: depth camera `s`'s scale, its reported depth over the true one (a scalar).
    pub const fn depth_scale(s: u64) -> Key {
        Key::symbol(b'd', s)
    }
    /// `N(s)`: how vehicle `s` travels off its base_link x axis (a Vector3: angle to the left,
    /// angle up, side-slip per m/s² of lateral specific force).
    pub const fn travel_direction(s: u64) -> Key {
        Key::symbol(b'n', s)
    }
    /// `W(s)`: the ratio of vehicle `s`'s wheels' effective rolling radius to the nominal one
    /// (a scalar, 1 when the odometry is exact).
    pub const fn wheel_scale(s: u64) -> Key {
        Key::symbol(b'w', s)
    }
    pub const fn chr(self) -> u8 {
        (self.0 >> INDEX_BITS) as u8
    }
    pub const fn index(self) -> u64 {
        self.0 & INDEX_MASK
    }
}

impl fmt::Display for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{}", char::from(self.chr()), self.index())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_match_gtsam_symbols() {
        for (key, chr, index) in [
            (Key::pose(0), b'x', 0),
            (Key::velocity(7), b'v', 7),
            (Key::bias(123_456), b'b', 123_456),
            (Key::landmark((1 << 40) + 5), b'l', (1 << 40) + 5),
            (Key::time_offset(0), b't', 0),
            (Key::mount_rotation(1), b'r', 1),
            (Key::mount_translation(0), b'm', 0),
            (Key::depth_scale(0), b'd', 0),
            (Key::heading_bias(12), b'h', 12),
            (Key::travel_direction(0), b'n', 0),
            (Key::clock_drift(1), b'c', 1),
        ] {
            assert_eq!(key.0, crate::ffi::bridge::symbol(chr, index), "{key}");
        }
        assert_eq!(Key::landmark(42).to_string(), "l42");
        assert_eq!(Key::pose(3).index(), 3);
    }
}
