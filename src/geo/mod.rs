//! WGS84 geodesy: the local East-North-Up frame every stage works in, anchored at a datum.
//! Conversions go through ECEF on the WGS84 ellipsoid (`map_3d`), exact to well below a
//! millimetre over a vineyard.

use map_3d::{enu2geodetic, geodetic2enu, Ellipsoid};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// An ENU rectangle, m; `x` east, `y` north.
#[derive(Clone, Debug, PartialEq)]
pub struct EnuRect {
    pub x: std::ops::Range<f64>,
    pub y: std::ops::Range<f64>,
}

/// A WGS84 position: latitude and longitude in degrees, ellipsoidal height in metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Geodetic {
    pub lat: f64,
    pub lon: f64,
    pub alt: f64,
}

impl Geodetic {
    /// Whether this is a place on Earth a survey can hold: latitude and longitude in range, a
    /// height between the Dead Sea and far above any vineyard. The reason when it is not.
    pub fn on_earth(&self) -> Result<(), String> {
        let Geodetic { lat, lon, alt } = *self;
        if lat.abs() <= 90.0 && lon.abs() <= 180.0 && (-1000.0..=10_000.0).contains(&alt) {
            Ok(())
        } else {
            Err(format!(
                "latitude {lat}, longitude {lon}, height {alt} m is not a place on Earth"
            ))
        }
    }
}

/// The origin of the local ENU frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Datum(pub Geodetic);

impl Datum {
    /// ENU coordinates (m) of a WGS84 position.
    pub fn to_enu(&self, p: &Geodetic) -> Vector3<f64> {
        let o = &self.0;
        let (e, n, u) = geodetic2enu(
            p.lat.to_radians(),
            p.lon.to_radians(),
            p.alt,
            o.lat.to_radians(),
            o.lon.to_radians(),
            o.alt,
            Ellipsoid::WGS84,
        );
        Vector3::new(e, n, u)
    }

    /// The WGS84 position of ENU coordinates (m).
    pub fn to_geodetic(&self, enu: &Vector3<f64>) -> Geodetic {
        let o = &self.0;
        let (lat, lon, alt) = enu2geodetic(
            enu.x,
            enu.y,
            enu.z,
            o.lat.to_radians(),
            o.lon.to_radians(),
            o.alt,
            Ellipsoid::WGS84,
        );
        Geodetic {
            lat: lat.to_degrees(),
            lon: lon.to_degrees(),
            alt,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DATUM: Datum = Datum(Geodetic {
        lat: 45.0,
        lon: 11.0,
        alt: 100.0,
    });

    #[test]
    fn small_steps_follow_the_radii_of_curvature() {
        // WGS84: a = 6 378 137 m, f = 1/298.257 223 563. At 45° the meridian radius is
        // M = a(1−e²)/(1−e² sin²φ)^1.5 and the prime-vertical radius N = a/√(1−e² sin²φ); at
        // height h a step dφ goes (M + h) dφ north and a step dλ (N + h) cos φ dλ east.
        let (a, f) = (6_378_137.0f64, 1.0 / 298.257_223_563);
        let e2 = f * (2.0 - f);
        let w = (1.0 - e2 * 0.5f64).sqrt(); // sin² 45° = ½
        let (m, n) = (a * (1.0 - e2) / w.powi(3), a / w);
        let step = 1e-5f64.to_radians();
        let p = DATUM.to_enu(&Geodetic {
            lat: 45.00001,
            lon: 11.0,
            alt: 100.0,
        });
        assert!((p.y - (m + 100.0) * step).abs() < 1e-7, "{p}");
        assert!(p.x.abs() < 1e-9, "{p}");
        let p = DATUM.to_enu(&Geodetic {
            lat: 45.0,
            lon: 11.00001,
            alt: 100.0,
        });
        assert!(
            (p.x - (n + 100.0) * 45f64.to_radians().cos() * step).abs() < 1e-7,
            "{p}"
        );
    }

    #[test]
    fn round_trip_over_a_vineyard_is_sub_millimetre() {
        for enu in [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(312.5, -87.25, 3.5),
            Vector3::new(-1500.0, 1200.0, -20.0),
        ] {
            let back = DATUM.to_enu(&DATUM.to_geodetic(&enu));
            assert!((back - enu).norm() < 1e-6, "{enu} → {back}");
        }
    }
}
