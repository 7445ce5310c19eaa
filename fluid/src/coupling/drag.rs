//! Di Felice-type drag on a disk in a suspension (docs/design.md §4.2; Di Felice 1994, with the
//! Dallavalle coefficient C_d(x) = (0.63 + 4.8/√x)²), per unit depth in 2D (A_p = d_p).

use serde::{Deserialize, Serialize};

/// The porosity exponent β of γ ∝ φ^(−β).
///
/// Default: [`DragExponent::DiFelice`]. Di Felice fitted β to sedimentation and fluidisation
/// data over the whole range of Reynolds numbers; it tends to 1.7 in the viscous and the inertial
/// limits and dips to 1.05 at φ Re ≈ 30. A collapsing immersed column passes through all these
/// regimes (creeping flow in the pore space, Re of tens at the front), so the Reynolds-dependent
/// law is the one valid along the whole run; `{ fixed = 1.8 }` reproduces the paper's printed
/// constant for comparison.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DragExponent {
    /// A constant β (the paper prints 1.8). TOML: `{ fixed = 1.8 }`.
    Fixed(f64),
    /// β = 1.7 − 0.65 exp(−(1.5 − log₁₀(φ Re))² / 2) (Di Felice 1994). TOML: `"di_felice"`.
    #[default]
    DiFelice,
}

impl DragExponent {
    /// β at the particle Reynolds number times porosity, `phi_re` = φ Re (Di Felice's Re, built on
    /// the superficial slip). At φ Re = 0, log₁₀ → −∞ and β → 1.7 (the viscous limit).
    pub fn beta(self, phi_re: f64) -> f64 {
        match self {
            DragExponent::Fixed(beta) => beta,
            DragExponent::DiFelice if phi_re > 0.0 => 1.7 - 0.65 * (-0.5 * (1.5 - phi_re.log10()).powi(2)).exp(),
            DragExponent::DiFelice => 1.7,
        }
    }
}

/// Dallavalle's drag coefficient C_d(x) = (0.63 + 4.8 / √x)² at Reynolds number x (> 0).
pub fn dallavalle(x: f64) -> f64 {
    (0.63 + 4.8 / x.sqrt()).powi(2)
}

/// The drag law of one fluid: density ρ_f (kg/m³), viscosity η (Pa·s), porosity exponent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DragLaw {
    pub rho: f64,
    pub eta: f64,
    pub exponent: DragExponent,
}

impl DragLaw {
    /// Particle Reynolds number Re = ρ_f Δu d_p / η.
    pub fn reynolds(&self, slip: f64, diameter: f64) -> f64 {
        self.rho * slip * diameter / self.eta
    }

    /// Drag coefficient γ (kg/(m·s), force per unit depth per unit slip) at slip speed
    /// Δu = |u_p − u_f| ≥ 0, porosity φ and diameter d_p:
    ///   γ = ½ ρ_f d_p Δu C_d(φ Re) φ^(−β)   (docs/design.md §4.2, A_p = d_p in 2D).
    /// With s = √(φ ρ_f d_p / η), √(φ Re) = s √Δu and Δu C_d(φ Re) = (0.63 √Δu + 4.8 / s)², so
    ///   γ = ½ ρ_f d_p (0.63 √Δu + 4.8 / s)² φ^(−β),
    /// finite at Δu = 0 where it is the Stokes-like γ₀ = ½ · 4.8² η φ^(−1−β) (no 0/0).
    pub fn gamma(&self, slip: f64, porosity: f64, diameter: f64) -> f64 {
        let s = (porosity * self.rho * diameter / self.eta).sqrt();
        let beta = self.exponent.beta(porosity * self.reynolds(slip, diameter));
        0.5 * self.rho * diameter * (0.63 * slip.sqrt() + 4.8 / s).powi(2) * porosity.powf(-beta)
    }

    /// Terminal slip speed u ≥ 0 of a free particle under the net force `weight` ≥ 0 (N/m), e.g.
    /// (ρ_p − ρ_f) V_p |g|: the root of γ(u) u = weight, by bracketing (doubling) and bisection
    /// to 1e-12 relative. γ(u) u grows from 0 without bound, so the root exists and is bracketed.
    pub fn terminal_slip(&self, weight: f64, porosity: f64, diameter: f64) -> f64 {
        let force = |u: f64| self.gamma(u, porosity, diameter) * u;
        if weight <= 0.0 {
            return 0.0;
        }
        // Start from the Stokes-like estimate u = W / γ₀.
        let mut hi = weight / self.gamma(0.0, porosity, diameter);
        while force(hi) < weight {
            hi *= 2.0;
        }
        let mut lo = 0.0;
        while hi - lo > 1e-12 * hi {
            let mid = 0.5 * (lo + hi);
            if force(mid) < weight {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const WATER: DragLaw = DragLaw { rho: 1000.0, eta: 1e-3, exponent: DragExponent::DiFelice };

    #[test]
    fn di_felice_exponent_has_its_limits_and_its_dip() {
        let e = DragExponent::DiFelice;
        assert_eq!(e.beta(0.0), 1.7);
        assert!((e.beta(1e-12) - 1.7).abs() < 1e-12);
        assert!((e.beta(1e12) - 1.7).abs() < 1e-12);
        assert!((e.beta(10f64.powf(1.5)) - 1.05).abs() < 1e-15);
        assert_eq!(DragExponent::Fixed(1.8).beta(123.0), 1.8);
    }

    #[test]
    fn small_slip_gives_the_finite_stokes_like_limit() {
        // γ₀ = ½ 4.8² η φ^(−1−β); at Δu = 1e-12 the inertial correction is 2 · 0.63 √Δu s / 4.8
        // relative, with s = √(φ ρ d / η) ≈ 35 here ≈ 9e-6: compare to 1e-4.
        let (phi, d) = (0.6f64, 2e-3);
        let gamma0 = 0.5 * 4.8f64.powi(2) * WATER.eta * phi.powf(-2.7);
        assert!((WATER.gamma(0.0, phi, d) - gamma0).abs() <= 1e-14 * gamma0);
        assert!((WATER.gamma(1e-12, phi, d) / gamma0 - 1.0).abs() < 1e-4);
        assert!(WATER.gamma(0.0, phi, d).is_finite());
        // The Stokes-like force is linear in the slip: F/Δu → γ₀.
        let (u1, u2) = (1e-9, 2e-9);
        assert!(((WATER.gamma(u2, phi, d) * u2) / (WATER.gamma(u1, phi, d) * u1) - 2.0).abs() < 1e-3);
    }

    #[test]
    fn large_slip_gives_newton_drag() {
        // Re → ∞: C_d → 0.63², γ Δu → ½ ρ d 0.63² Δu² φ^(−1.7). At φ Re = 1.6e8 the viscous
        // term 4.8/√(φ Re) is 6e-4 of 0.63, so C_d exceeds 0.63² by 1.2e-3: compare to 2e-3.
        let (phi, d, u) = (0.8f64, 2e-3, 1e5);
        let newton = 0.5 * WATER.rho * d * 0.63f64.powi(2) * u * u * phi.powf(-1.7);
        assert!((WATER.gamma(u, phi, d) * u / newton - 1.0).abs() < 2e-3);
    }

    #[test]
    fn gamma_is_the_law_as_printed() {
        // Away from Δu = 0, the rewritten form equals ½ ρ d Δu C_d(φ Re) φ^(−β) to round-off.
        for (u, phi) in [(0.01, 0.5), (0.3, 0.9), (3.0, 1.0)] {
            let d = 1e-3;
            let re = WATER.reynolds(u, d);
            let printed = 0.5 * WATER.rho * d * u * dallavalle(phi * re) * phi.powf(-WATER.exponent.beta(phi * re));
            assert!((WATER.gamma(u, phi, d) / printed - 1.0).abs() < 1e-13);
        }
    }

    #[test]
    fn terminal_slip_balances_the_weight() {
        for (phi, weight) in [(1.0, 1e-6), (0.7, 1e-3), (0.45, 10.0)] {
            let d = 3e-3;
            let u = WATER.terminal_slip(weight, phi, d);
            assert!((WATER.gamma(u, phi, d) * u / weight - 1.0).abs() < 1e-11, "φ = {phi}");
        }
        assert_eq!(WATER.terminal_slip(0.0, 0.5, 1e-3), 0.0);
    }

    #[test]
    fn exponent_settings_read_from_toml() {
        #[derive(Deserialize)]
        struct S {
            e: DragExponent,
        }
        assert_eq!(toml::from_str::<S>("e = \"di_felice\"").unwrap().e, DragExponent::DiFelice);
        assert_eq!(toml::from_str::<S>("e = { fixed = 1.8 }").unwrap().e, DragExponent::Fixed(1.8));
    }
}
