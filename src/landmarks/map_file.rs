//! A map's GeoJSON with what vinept's own maps add to a survey: each landmark's σ east and north
//! and the datum of the ENU frame the map was made in.

use std::path::Path;

use super::{read_geojson, read_json, GeoJsonError, MapPoint, PropertyNames};
use crate::geo::{Datum, Geodetic};

/// A map's file (a prior map, a season's map): its landmarks, each one's σ east and north where it gives them
/// (vinept's `sigma_e`, `sigma_n`), and the datum it names (vinept's `enu_datum`), if any.
pub struct MapFile {
    pub points: Vec<MapPoint>,
    pub sigmas: Vec<Option<(f64, f64)>>,
    pub datum: Option<Datum>,
}

impl MapFile {
    pub fn read(path: &Path, names: &PropertyNames) -> Result<MapFile, GeoJsonError> {
        let points = read_geojson(path, names)?;
        let json = read_json(path)?;
        let sigmas = json["features"]
            .as_array()
            .map_or_else(Vec::new, |features| {
                features
                    .iter()
                    .map(|f| {
                        let p = &f["properties"];
                        p["sigma_e"]
                            .as_f64()
                            .zip(p["sigma_n"].as_f64())
                            .filter(|(e, n)| *e > 0.0 && *n > 0.0 && e.is_finite() && n.is_finite())
                    })
                    .collect()
            });
        let d = &json["vinept"]["enu_datum"];
        let datum = match (d["lat"].as_f64(), d["lon"].as_f64(), d["alt"].as_f64()) {
            (Some(lat), Some(lon), Some(alt)) => Some(Datum(Geodetic { lat, lon, alt })),
            _ => None,
        };
        Ok(MapFile {
            points,
            sigmas,
            datum,
        })
    }

    /// The datum the file names, else its first landmark's position.
    pub fn datum(&self) -> Option<Datum> {
        self.datum
            .or_else(|| self.points.first().map(|p| Datum(p.position)))
    }
}
