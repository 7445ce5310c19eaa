//! Forward-mode automatic differentiation with a fixed number of partial derivatives: the element
//! residual is written once over [`Scalar`], evaluated on dual numbers seeded with the element's
//! unknowns it yields the exact (consistent) element Jacobian of the Newton method, and on `f64`
//! the residual alone, bit for bit the value part of the dual evaluation.

use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub};

/// The arithmetic the element residual is written in: `f64` (values) or [`Dual`] (values and
/// derivatives). Every operation's value is the same `f64` operation, so both give the same
/// residual to the last bit (there is no division: its dual form a · (1/b) would round
/// differently from a / b).
pub trait Scalar: Copy + Add<Output = Self> + AddAssign + Sub<Output = Self> + Neg<Output = Self> + Mul<Output = Self> + Add<f64, Output = Self> + Mul<f64, Output = Self> {
    const ZERO: Self;
    fn constant(value: f64) -> Self;
    fn value(self) -> f64;
    fn sqrt(self) -> Self;
    fn recip(self) -> Self;
    /// The smaller of two values (the first if they are equal).
    fn min(self, other: Self) -> Self;
    fn scale(self, s: f64) -> Self;
}

impl Scalar for f64 {
    const ZERO: Self = 0.0;
    #[inline]
    fn constant(value: f64) -> Self {
        value
    }
    #[inline]
    fn value(self) -> f64 {
        self
    }
    #[inline]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline]
    fn recip(self) -> Self {
        1.0 / self
    }
    #[inline]
    fn min(self, other: Self) -> Self {
        if self <= other { self } else { other }
    }
    #[inline]
    fn scale(self, s: f64) -> Self {
        self * s
    }
}

impl<const N: usize> Scalar for Dual<N> {
    const ZERO: Self = Self::ZERO;
    #[inline]
    fn constant(value: f64) -> Self {
        Self::constant(value)
    }
    #[inline]
    fn value(self) -> f64 {
        self.value
    }
    #[inline]
    fn sqrt(self) -> Self {
        Self::sqrt(self)
    }
    #[inline]
    fn recip(self) -> Self {
        Self::recip(self)
    }
    #[inline]
    fn min(self, other: Self) -> Self {
        Self::min(self, other)
    }
    #[inline]
    fn scale(self, s: f64) -> Self {
        Self::scale(self, s)
    }
}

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
