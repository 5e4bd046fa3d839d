//! The campaign simulator (`vinept simulate`, issue 4): so far the vineyard layout and its
//! ground truth; the trajectory, sensors, renderer and MCAP output follow.

pub mod layout;
