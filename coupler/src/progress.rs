//! The coupler's progress bar: simulated time, steps per second, kinetic energy of the grains.

use indicatif::{ProgressBar, ProgressStyle};
use std::time::Instant;

/// A bar over simulated time up to `max_time` (s), in ms; hidden when `quiet`.
pub fn bar(quiet: bool, max_time: f64) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new((max_time * 1e3).ceil() as u64);
    bar.set_style(ProgressStyle::with_template("coupled [{elapsed_precise}] {bar:30} t = {pos} ms / {len} ms, {msg}").expect("valid template"));
    bar
}

pub fn update(bar: &ProgressBar, time: f64, steps: u64, started: Instant, kinetic_energy: f64) {
    bar.set_position((time * 1e3) as u64);
    let rate = steps as f64 / started.elapsed().as_secs_f64().max(1e-9);
    bar.set_message(format!("{rate:.0} steps/s, KE/m = {kinetic_energy:.2e} J/kg"));
}
