//! End-to-end tests of the `vinept` binary: each builds its own small campaign or file, runs
//! a command and checks what it printed and wrote against independent truth.

mod ablation;
mod commands;
mod common;
mod detect;
mod eval_map;
mod eval_perception;
mod hostile_input;
mod inventory;
mod localize;
mod map;
mod perceive;
mod perception_metrics;
mod regression;
mod seasons;
