//! Perception metrics: average precision of the instance masks and boxes ([`detection`], as
//! pycocotools' COCOeval), HOTA of the tracks ([`tracking`], as TrackEval), and the COCO and
//! MOTChallenge files both tools read ([`formats`]); the paper's Table II over sequences
//! ([`table`]).

pub mod detection;
pub mod formats;
pub mod table;
pub mod tracking;
