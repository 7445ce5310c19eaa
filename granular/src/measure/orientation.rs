//! Orientation of elongated grains to the horizontal, and its histogram (Coppin et al. 2022, Fig. 2).

use serde::Serialize;
use std::f64::consts::{FRAC_PI_2, PI};

/// A rod is symmetric under θ → θ + π: its orientation to the horizontal is θ folded into [−π/2, π/2).
pub fn fold_orientation(theta: f64) -> f64 {
    let a = (theta + FRAC_PI_2).rem_euclid(PI) - FRAC_PI_2;
    // rem_euclid may round up to exactly π for inputs just below a multiple of π.
    if a >= FRAC_PI_2 { a - PI } else { a }
}

/// Histogram of grain orientations over [−π/2, π/2) with bins of width δθ: density_j =
/// (grains in bin j) / (N δθ), so that Σ density_j δθ = 1; with the mean and standard deviation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OrientationHistogram {
    /// Bin edges (rad), one more than the bins.
    pub edges: Vec<f64>,
    /// Probability density per bin (1/rad).
    pub density: Vec<f64>,
    /// Mean and standard deviation of the folded orientations (rad).
    pub mean: f64,
    pub std: f64,
}

impl OrientationHistogram {
    /// Histogram of the folded `angles` with bins of width close to `bin` (rad), adjusted so that
    /// a whole number of bins spans π.
    pub fn new(angles: &[f64], bin: f64) -> Self {
        let bins = ((PI / bin).round() as usize).max(1);
        let width = PI / bins as f64;
        let folded: Vec<f64> = angles.iter().map(|&a| fold_orientation(a)).collect();
        let mut counts = vec![0usize; bins];
        for &a in &folded {
            counts[(((a + FRAC_PI_2) / width) as usize).min(bins - 1)] += 1;
        }
        let n = folded.len().max(1) as f64;
        let mean = folded.iter().sum::<f64>() / n;
        let var = folded.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / n;
        Self {
            edges: (0..=bins).map(|j| -FRAC_PI_2 + j as f64 * width).collect(),
            density: counts.iter().map(|&c| c as f64 / (n * width)).collect(),
            mean,
            std: var.sqrt(),
        }
    }
}
