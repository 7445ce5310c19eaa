//! Forward-mode automatic differentiation with a fixed number of partial derivatives: the element
//! residual is written once, evaluated on dual numbers seeded with the element's unknowns, and
//! yields the exact (consistent) element Jacobian of the Newton method.

use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub};

/// a + Σ_k ε_k ∂a/∂x_k with ε_j ε_k = 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dual<const N: usize> {
    pub value: f64,
    pub grad: [f64; N],
}

impl<const N: usize> Dual<N> {
    pub const ZERO: Self = Self { value: 0.0, grad: [0.0; N] };

    /// A constant (zero derivatives).
    #[inline]
    pub fn constant(value: f64) -> Self {
        Self { value, grad: [0.0; N] }
    }

    /// The `k`-th independent variable, with value `value`.
    #[inline]
    pub fn variable(value: f64, k: usize) -> Self {
        let mut grad = [0.0; N];
        grad[k] = 1.0;
        Self { value, grad }
    }

    /// Chain rule for a scalar function with value f(a) and derivative f'(a).
    #[inline]
    fn chain(self, f: f64, df: f64) -> Self {
        Self { value: f, grad: self.grad.map(|g| g * df) }
    }

    #[inline]
    pub fn sqrt(self) -> Self {
        let s = self.value.sqrt();
        // d√a = da / (2√a); at a = 0 the derivative is taken as 0 (used for |u| at rest).
        self.chain(s, if s > 0.0 { 0.5 / s } else { 0.0 })
    }

    #[inline]
    pub fn recip(self) -> Self {
        let r = 1.0 / self.value;
        self.chain(r, -r * r)
    }

    /// The smaller of two values, with the derivatives of the one chosen.
    #[inline]
    pub fn min(self, other: Self) -> Self {
        if self.value <= other.value { self } else { other }
    }

    #[inline]
    pub fn scale(self, s: f64) -> Self {
        Self { value: self.value * s, grad: self.grad.map(|g| g * s) }
    }
}

impl<const N: usize> Add for Dual<N> {
    type Output = Self;
    #[inline]
    fn add(mut self, o: Self) -> Self {
        self.value += o.value;
        for k in 0..N {
            self.grad[k] += o.grad[k];
        }
        self
    }
}

impl<const N: usize> AddAssign for Dual<N> {
    #[inline]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}

impl<const N: usize> Sub for Dual<N> {
    type Output = Self;
    #[inline]
    fn sub(mut self, o: Self) -> Self {
        self.value -= o.value;
        for k in 0..N {
            self.grad[k] -= o.grad[k];
        }
        self
    }
}

impl<const N: usize> Neg for Dual<N> {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        self.scale(-1.0)
    }
}

impl<const N: usize> Mul for Dual<N> {
    type Output = Self;
    #[inline]
    fn mul(self, o: Self) -> Self {
        let mut grad = [0.0; N];
        for k in 0..N {
            grad[k] = self.grad[k] * o.value + self.value * o.grad[k];
        }
        Self { value: self.value * o.value, grad }
    }
}

impl<const N: usize> Div for Dual<N> {
    type Output = Self;
    #[inline]
    fn div(self, o: Self) -> Self {
        self * o.recip()
    }
}

impl<const N: usize> Add<f64> for Dual<N> {
    type Output = Self;
    #[inline]
    fn add(mut self, o: f64) -> Self {
        self.value += o;
        self
    }
}

impl<const N: usize> Mul<f64> for Dual<N> {
    type Output = Self;
    #[inline]
    fn mul(self, o: f64) -> Self {
        self.scale(o)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_of_a_composite_function_are_exact() {
        // f(x, y) = √(x² + y²) / (1 + x y): compare with the hand-derived gradient.
        let (x0, y0) = (0.7, -1.3);
        let x = Dual::<2>::variable(x0, 0);
        let y = Dual::<2>::variable(y0, 1);
        let f = (x * x + y * y).sqrt() / (x * y + 1.0);
        let r = (x0 * x0 + y0 * y0).sqrt();
        let d = 1.0 + x0 * y0;
        let fx = x0 / (r * d) - r * y0 / (d * d);
        let fy = y0 / (r * d) - r * x0 / (d * d);
        // Same expression evaluated in a different order: agreement to a few ulps.
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-13 * b.abs();
        assert!(close(f.value, r / d) && close(f.grad[0], fx) && close(f.grad[1], fy), "{f:?} vs {fx}, {fy}");
    }
}
