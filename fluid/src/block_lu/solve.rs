//! The triangular solves with the factors of P A Pᵀ = L U: x = Pᵀ U⁻¹ L⁻¹ P b. Forward
//! substitution in postorder (each supernode's own rows in its pivot order, then L₂₁ times
//! them subtracted from the rows below), back substitution in reverse order (U₁₂ times the
//! rows below, then U₁₁ backwards), each a dense triangular solve per supernode.

use super::BlockLu;

impl BlockLu {
    /// Solves A x = b in place (`y` holds b on entry, x on return); `work`: n scratch values.
    pub(crate) fn solve(&self, y: &mut [f64], work: &mut [f64]) {
        for (k, &old) in self.perm.iter().enumerate() {
            work[k] = y[old];
        }
        let x = work;
        let mut t = vec![0.0; self.begin.windows(2).map(|b| b[1] - b[0]).max().unwrap_or(0)];
        let mut gathered = vec![0.0; (0..self.begin.len() - 1).map(|s| self.ptr[s + 1] - self.ptr[s]).max().unwrap_or(0)];
        for s in 0..self.begin.len() - 1 {
            let (b, w, m) = (self.begin[s], self.begin[s + 1] - self.begin[s], self.ptr[s + 1] - self.ptr[s]);
            let l = &self.values[self.value_ptr[s]..][..m * w];
            let below = &self.rows[self.ptr[s] + w..self.ptr[s + 1]];
            for (ti, &p) in t.iter_mut().zip(&self.pivots[b..b + w]) {
                *ti = x[b + p];
            }
            let g = &mut gathered[..m - w];
            g.fill(0.0);
            for j in 0..w {
                let (done, rest) = t[..w].split_at_mut(j + 1);
                for (ti, &lij) in rest.iter_mut().zip(&l[j * m + j + 1..j * m + w]) {
                    *ti -= lij * done[j];
                }
                for (gi, &lij) in g.iter_mut().zip(&l[w + j * m..(j + 1) * m]) {
                    *gi += lij * done[j];
                }
            }
            for (&r, &gi) in below.iter().zip(g.iter()) {
                x[r] -= gi;
            }
            x[b..b + w].copy_from_slice(&t[..w]);
        }
        for s in (0..self.begin.len() - 1).rev() {
            let (b, w, m) = (self.begin[s], self.begin[s + 1] - self.begin[s], self.ptr[s + 1] - self.ptr[s]);
            let l = &self.values[self.value_ptr[s]..][..m * w];
            let upper = &self.values[self.value_ptr[s] + m * w..self.value_ptr[s + 1]];
            let below = &self.rows[self.ptr[s] + w..self.ptr[s + 1]];
            let g = &mut gathered[..m - w];
            for (gi, &r) in g.iter_mut().zip(below) {
                *gi = x[r];
            }
            for i in 0..w {
                t[i] = x[b + i] - dot(&upper[i * (m - w)..][..m - w], g);
            }
            for j in (0..w).rev() {
                t[j] /= l[j + j * m];
                let (rest, done) = t[..w].split_at_mut(j);
                for (ti, &lij) in rest.iter_mut().zip(&l[j * m..j * m + j]) {
                    *ti -= lij * done[0];
                }
            }
            x[b..b + w].copy_from_slice(&t[..w]);
        }
        for (k, &old) in self.perm.iter().enumerate() {
            y[old] = x[k];
        }
    }
}

/// Σ aᵢ bᵢ in eight interleaved partial sums: eight lanes let the compiler vectorise, and the
/// order of the sums is the same at every call, so solves repeat bit for bit.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut sums = [0.0; 8];
    for (a, b) in a.chunks_exact(8).zip(b.chunks_exact(8)) {
        for k in 0..8 {
            sums[k] += a[k] * b[k];
        }
    }
    let tail = a.len() - a.len() % 8;
    sums.iter().sum::<f64>() + a[tail..].iter().zip(&b[tail..]).map(|(a, b)| a * b).sum::<f64>()
}
