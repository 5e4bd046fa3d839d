//! Landmark files by extension: GeoJSON (`.geojson`, `.json`; see [`read_geojson`]) or CSV
//! (`.csv`). A CSV has a header row naming its columns, in any order, others ignored:
//!
//! - the class column (`class`, or the name in `[ground_truth]`), `pole` or `trunk` (those names
//!   too, compared case-insensitively);
//! - `id` (default: the data row's index from 0) and `row` (empty: none), both integers;
//! - the position: `lat`, `lon` and optionally `alt` in WGS84 (vinept's `map.csv`), or else
//!   `east`, `north` and optionally `up` in metres in a local ENU frame, whose datum is given by
//!   the file's first line, vinept's datum comment as in `trajectory.tum`
//!   (`# vinept ENU datum lat lon alt: 44.5 11.35 40.0`), or by the caller (`--gt-datum`).
//!
//! Lines starting with `#` are comments. Errors name the file and the line (1-based).

use std::path::Path;

use super::{read_geojson, GeoJsonError, MapPoint, PropertyNames};
use crate::geo::{Datum, Geodetic};
use crate::io::tum::parse_datum_line;

#[derive(Debug, thiserror::Error)]
pub enum LandmarkFileError {
    #[error(transparent)]
    GeoJson(#[from] GeoJsonError),
    #[error("{path}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {message}")]
    Line {
        path: String,
        line: usize,
        message: String,
    },
    #[error("{path}: {message}")]
    File { path: String, message: String },
}

/// The landmarks of a GeoJSON or CSV file, told apart by the extension. `datum` places an ENU CSV
/// that has no datum line; it is an error for any other file, so it is never silently ignored.
pub fn read_landmarks(
    path: &Path,
    names: &PropertyNames,
    datum: Option<Datum>,
) -> Result<Vec<MapPoint>, LandmarkFileError> {
    let file = |message: String| LandmarkFileError::File {
        path: path.display().to_string(),
        message,
    };
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("csv") => read_csv(path, names, datum),
        Some("geojson" | "json") if datum.is_some() => Err(file(
            "a GeoJSON file is in WGS84: a datum is only for an ENU CSV".into(),
        )),
        Some("geojson" | "json") => Ok(read_geojson(path, names)?),
        _ => Err(file("expected a .geojson, .json or .csv file".into())),
    }
}

/// Reads a CSV of landmarks (the format in the module's documentation).
pub fn read_csv(
    path: &Path,
    names: &PropertyNames,
    datum: Option<Datum>,
) -> Result<Vec<MapPoint>, LandmarkFileError> {
    let shown = path.display().to_string();
    let line_error = |line: usize, message: String| LandmarkFileError::Line {
        path: shown.clone(),
        line,
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|source| LandmarkFileError::Io {
        path: shown.clone(),
        source,
    })?;
    let file_datum = text
        .lines()
        .next()
        .and_then(parse_datum_line)
        .transpose()
        .map_err(|m| line_error(1, m))?;
    if file_datum.is_some() && datum.is_some() {
        return Err(line_error(
            1,
            "the file names its datum; a datum from elsewhere is only for a file without one"
                .into(),
        ));
    }
    let datum = file_datum.or(datum);

    let mut reader = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let csv_error = |e: csv::Error| {
        let line = e.position().map_or(1, |p| p.line() as usize);
        line_error(line, e.to_string())
    };
    let header = reader.headers().map_err(csv_error)?.clone();
    let header_line = reader.position().line() as usize;
    let column = |name: &str| header.iter().position(|h| h.eq_ignore_ascii_case(name));
    let class_column = column(&names.class).ok_or_else(|| {
        line_error(
            header_line,
            format!("no {:?} column in the header", names.class),
        )
    })?;
    let (id_column, row_column) = (column(&names.id), column(&names.row));
    // Geographic columns first: vinept's map.csv has both, and its ENU frame's datum is not in it.
    let position = match (column("lat"), column("lon"), column("east"), column("north")) {
        (Some(lat), Some(lon), _, _) => Position::Geodetic { lat, lon, alt: column("alt") },
        (_, _, Some(east), Some(north)) => match datum {
            Some(datum) => Position::Enu { datum, east, north, up: column("up") },
            None => return Err(line_error(1, "east/north columns but no datum: start the file with vinept's datum line (# vinept ENU datum lat lon alt: LAT LON ALT) or give one".into())),
        },
        _ => return Err(line_error(header_line, "the header needs lat and lon, or east and north columns".into())),
    };

    let mut points = Vec::new();
    for (index, record) in reader.records().enumerate() {
        let record = record.map_err(csv_error)?;
        let line = record.position().map_or(0, |p| p.line() as usize);
        let fail = |message: String| line_error(line, message);
        let field = |c: usize| record.get(c).unwrap_or_default();
        let number = |c: usize, name: &str| {
            field(c)
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| fail(format!("{name} = {:?} is not a number", field(c))))
        };
        let optional = |c: Option<usize>, name: &str| {
            c.filter(|&c| !field(c).is_empty())
                .map(|c| number(c, name))
                .transpose()
                .map(|v| v.unwrap_or(0.0))
        };
        let integer = |c: Option<usize>, name: &str| {
            c.filter(|&c| !field(c).is_empty())
                .map(|c| {
                    field(c)
                        .parse::<u64>()
                        .map_err(|_| fail(format!("{name} = {:?} is not a whole number", field(c))))
                })
                .transpose()
        };
        let class = names.parse_class(field(class_column)).map_err(&fail)?;
        let id = integer(id_column, &names.id)?.unwrap_or(index as u64);
        let row = integer(row_column, &names.row)?
            .map(|r| {
                u32::try_from(r).map_err(|_| fail(format!("{} = {r} is too large", names.row)))
            })
            .transpose()?;
        let position = match &position {
            Position::Geodetic { lat, lon, alt } => Geodetic {
                lat: number(*lat, "lat")?,
                lon: number(*lon, "lon")?,
                alt: optional(*alt, "alt")?,
            },
            Position::Enu {
                datum,
                east,
                north,
                up,
            } => datum.to_geodetic(&nalgebra::Vector3::new(
                number(*east, "east")?,
                number(*north, "north")?,
                optional(*up, "up")?,
            )),
        };
        position.on_earth().map_err(&fail)?;
        points.push(MapPoint {
            id,
            class,
            row,
            position,
        });
    }
    Ok(points)
}

/// Where a CSV keeps the position: column indices.
enum Position {
    Geodetic {
        lat: usize,
        lon: usize,
        alt: Option<usize>,
    },
    Enu {
        datum: Datum,
        east: usize,
        north: usize,
        up: Option<usize>,
    },
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::landmarks::LandmarkClass;

    #[test]
    fn reads_wgs84_and_enu_csv_and_names_the_line_of_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let names = PropertyNames::default();
        let path = dir.path().join("map.csv");
        // vinept's map.csv: lat/lon win over east/north (whose datum is not in the file).
        std::fs::write(&path, "id,class,east,north,up,lat,lon,alt,n_obs,row\n7,Pole,1.0,2.0,0.0,44.5,11.35,40.5,3,\n8,trunk,0,0,0,44.6,11.4,41,2,4\n").unwrap();
        let points = read_landmarks(&path, &names, None).unwrap();
        assert_eq!(
            points[0],
            MapPoint {
                id: 7,
                class: LandmarkClass::Pole,
                row: None,
                position: Geodetic {
                    lat: 44.5,
                    lon: 11.35,
                    alt: 40.5
                }
            }
        );
        assert_eq!(
            (points[1].id, points[1].row, points[1].position.lon),
            (8, Some(4), 11.4)
        );

        // An ENU CSV 3 m east and 4 m north of its datum line, the datum 40 m up.
        let datum = Datum(Geodetic {
            lat: 44.5,
            lon: 11.35,
            alt: 40.0,
        });
        let enu = dir.path().join("gt.csv");
        std::fs::write(
            &enu,
            format!(
                "{}# a comment\nid,class,row,east,north\n3,trunk,2,3.0,4.0\n",
                crate::io::tum::datum_line(&datum)
            ),
        )
        .unwrap();
        let points = read_landmarks(&enu, &names, None).unwrap();
        let back = datum.to_enu(&points[0].position);
        assert!(
            (back - nalgebra::Vector3::new(3.0, 4.0, 0.0)).norm() < 1e-9,
            "{back}"
        );
        assert_eq!(
            (points[0].id, points[0].class, points[0].row),
            (3, LandmarkClass::Trunk, Some(2))
        );
        let e = read_landmarks(&enu, &names, Some(datum))
            .unwrap_err()
            .to_string();
        assert!(e.contains("gt.csv:1: the file names its datum"), "{e}");

        // Without the datum line: the caller's datum, or an error.
        std::fs::write(
            &enu,
            "id,class,row,east,north\n3,trunk,2,3.0,4.0\n4,pole,2,x,1\n",
        )
        .unwrap();
        let e = read_landmarks(&enu, &names, None).unwrap_err().to_string();
        assert!(
            e.contains("gt.csv:1: east/north columns but no datum"),
            "{e}"
        );
        let e = read_landmarks(&enu, &names, Some(datum))
            .unwrap_err()
            .to_string();
        assert!(e.contains("gt.csv:3: east = \"x\" is not a number"), "{e}");
        std::fs::write(&enu, "id,class,row,east,north\n3,vine,2,3.0,4.0\n").unwrap();
        let e = read_landmarks(&enu, &names, Some(datum))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("gt.csv:2: class = \"vine\" is neither \"pole\" nor \"trunk\""),
            "{e}"
        );
        std::fs::write(&enu, "id,class,row,east,north\n3,pole,2,3.0\n").unwrap();
        let e = read_landmarks(&enu, &names, Some(datum))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with(&format!("{}:2: ", enu.display())), "{e}");
        assert!(read_landmarks(&dir.path().join("gt.txt"), &names, None)
            .unwrap_err()
            .to_string()
            .contains("expected a .geojson, .json or .csv file"));
    }
}
