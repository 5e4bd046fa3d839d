//! The campaign simulator (`vinept simulate`, issue 4): so far the vineyard layout with its
//! ground truth, and the rover's traverse; sensors, renderer and MCAP output follow.

pub mod layout;
pub mod sensors;
pub mod trajectory;
