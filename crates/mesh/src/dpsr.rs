//! Differentiable Poisson surface reconstruction (DPSR, Shape as Points): oriented points in the
//! unit cube -> indicator-like field `phi` on an `R^3` periodic grid, positive outside, negative
//! inside, surface at 0, with an exact backward to point positions and point vectors.
//!
//! Forward (ALGORITHM.md section 5), node `i` at `i / R`, grid layout `(i R + j) R + k`:
//! 1. scatter the vectors `w n` trilinearly (periodic) -> `V` (3 channels, one at a time);
//! 2. `V^ = rfftn(V)`, `Phi^ = sum_d m_d V^_d` with `m_d = -i omega_d G / (-|omega|^2 + 1e-6)`,
//!    `omega = 2 pi k` (integer frequencies: fftfreq on axes 0, 1, rfftfreq on axis 2),
//!    `G = exp(-0.5 (2 sigma |k| / R)^2)`, `m(0) = 0`; `r = irfftn(Phi^)` (numpy's normalisation);
//! 3. `s = mean_p r(p)` (trilinear, unweighted), `c = r[0] - s`, `phi = 0.5 (r - s) / c`: this is
//!    `-0.5 (r - s) / |c|` followed by the sign fix that makes the corner +0.5;
//! 4. optionally blend with a surface prior ([`prior`]): `phi = keep phi + (1 - keep) 0.5`.
//!
//! Backward: steps 4 and 3 in closed form (including the shift's dependence on the points);
//! step 2 is a real linear operator whose adjoint is the same pipeline with `conj(m_d)`: the
//! rfft/irfft Hermitian weights (1 for the DC and Nyquist bins, 2 elsewhere, and their inverses)
//! cancel between the adjoint of `irfft` and that of `rfft`, and the imaginary parts of the DC
//! and Nyquist bins are dropped in both directions (checked by finite differences in f64);
//! step 1's adjoint is trilinear sampling, and its position gradient the weights' gradient.
//!
//! Memory (f32): the solver holds four grid-sized buffers (a real scratch, the half-spectrum
//! scratch, the accumulated spectrum, the field), about `4 x 4 R^3` bytes (2.1 GiB at R = 512), plus
//! a fifth with the surface prior; the backward uses the same buffers.

mod fft;
pub mod prior;
mod reconstruct;
mod trilinear;

use fft::Fft3;
pub use fft::FftError;
use num_traits::Float;
use rayon::prelude::*;
use realfft::num_complex::Complex;
use realfft::FftNum;
pub use reconstruct::{poisson_mesh, PoissonOptions};
use trilinear::{mark_sampled_rows, sample, sample_grad, scatter, PlaneBuckets};

/// The field's value outside the surface (the corner's +0.5 of step 3, the prior's blend
/// target): a grid padded with a layer of it closes the zero level set where the surface leaves
/// the grid. The value of the padding layer of every DPSR mesh (the proxy chain of `train` and
/// its wgpu twin, [`poisson_mesh`]).
pub const PAD: f64 = 0.5;
/// The Laplacian regulariser of the spectral solve.
pub const LAPLACIAN_EPS: f64 = 1e-6;
/// Points per chunk in deterministic parallel sums.
const SUM_CHUNK: usize = 4096;

/// Why a field cannot be solved.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DpsrError {
    #[error("grid resolution {0} is not supported (need 4 ..= 2048)")]
    Resolution(usize),
    #[error("Gaussian filter sigma {0} must be finite and >= 0")]
    Sigma(f64),
    #[error("no points to reconstruct from")]
    EmptyPoints,
    #[error("{what} has {got} entries, expected {expected}")]
    LengthMismatch {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("point {index} has a non-finite position or vector")]
    NonFinite { index: usize },
    #[error("point {index} lies outside the unit cube (normalise the points first)")]
    OutsideUnitCube { index: usize },
    #[error(
        "degenerate field: the corner equals the mean at the points (zero or cancelling vectors?)"
    )]
    Degenerate,
    #[error("backward called before a successful forward")]
    NoForward,
    #[error(transparent)]
    Fft(#[from] FftError),
    #[error(transparent)]
    Iso(#[from] crate::isosurface::IsoError),
}

/// Gradients of a scalar loss w.r.t. the solver's inputs.
#[derive(Clone, Debug, PartialEq)]
pub struct DpsrGrads<T> {
    pub points: Vec<[T; 3]>,
    pub vectors: Vec<[T; 3]>,
}

/// What the forward keeps for the backward.
struct Saved<T> {
    shift: T,
    corner: T,
}

/// The spectral operator of one resolution: FFT plans and the per-axis frequency tables.
struct Operator<T: FftNum> {
    r: usize,
    fft: Fft3<T>,
    /// Signed integer frequency of each index on axes 0 and 1, and of each bin on axis 2.
    freq_c: Vec<T>,
    freq_z: Vec<T>,
    /// Per-axis Gaussian factors (`G` is separable).
    gauss_c: Vec<T>,
    gauss_z: Vec<T>,
    /// [`Operator::kernel`] at every bin, layout `(j R + i) nzc + kz` (a spectrum's), for grids
    /// up to [`TABLE_MAX_RES`]: the six spectral multiplies of a forward and backward read it
    /// instead of evaluating it (a division and a dozen operations per bin each time); half a
    /// real grid of memory.
    table: Option<Vec<T>>,
}

/// The largest grid whose kernel is tabulated. Measured (2 threads, AMD EPYC): at R = 256 the
/// table makes `proxy_fwdbwd_r256` 13% faster; at R = 512 it saves nothing (reading 270 MB six
/// times costs what evaluating saves) and adds 262 MiB.
const TABLE_MAX_RES: usize = 256;

/// A DPSR solver for one resolution, with cached FFT plans and reusable buffers.
pub struct DpsrSolver<T: FftNum + Float> {
    op: Operator<T>,
    real: Vec<T>,
    half: Vec<Complex<T>>,
    spec: Vec<Complex<T>>,
    phi: Vec<T>,
    keep: Option<Vec<T>>,
    blended: Vec<T>,
    buckets: PlaneBuckets<T>,
    /// Per grid row `(i, j)`, whether a point's trilinear corner lies on it (the backward's).
    sampled_rows: Vec<bool>,
    saved: Option<Saved<T>>,
}

fn cast<T: Float>(x: f64) -> T {
    T::from(x).unwrap_or_else(T::zero)
}

impl<T: FftNum + Float> Operator<T> {
    /// `-i omega_d G / (-|omega|^2 + eps) / R^3` without the `-i omega_d` factor, at bin
    /// `(i, j, kz)`; 0 at the origin.
    #[inline]
    fn kernel(&self, i: usize, j: usize, kz: usize) -> T {
        if i == 0 && j == 0 && kz == 0 {
            return T::zero();
        }
        let (ki, kj, kk) = (self.freq_c[i], self.freq_c[j], self.freq_z[kz]);
        let tau = cast::<T>(2.0 * std::f64::consts::PI);
        let k2 = ki * ki + kj * kj + kk * kk;
        let g = self.gauss_c[i] * self.gauss_c[j] * self.gauss_z[kz];
        let n = cast::<T>((self.r * self.r * self.r) as f64);
        g / ((-(tau * tau) * k2 + cast(LAPLACIAN_EPS)) * n)
    }

    /// Calls `f(i, kz, kernel(i, j, kz))` for every bin of line set `j`, in `(i, kz)` order,
    /// reading the table where there is one (the choice is made once per line set, so that
    /// neither loop branches per bin).
    #[inline(always)]
    fn each_bin(&self, j: usize, mut f: impl FnMut(usize, usize, T)) {
        let (r, nzc) = (self.r, self.fft.nzc);
        match &self.table {
            Some(t) => {
                let tj = &t[j * r * nzc..(j + 1) * r * nzc];
                for (i, row) in tj.chunks_exact(nzc).enumerate() {
                    for (kz, &kernel) in row.iter().enumerate() {
                        f(i, kz, kernel);
                    }
                }
            }
            None => {
                for i in 0..r {
                    for kz in 0..nzc {
                        f(i, kz, self.kernel(i, j, kz));
                    }
                }
            }
        }
    }

    fn omega(&self, d: usize, i: usize, j: usize, kz: usize) -> T {
        let tau = cast::<T>(2.0 * std::f64::consts::PI);
        tau * match d {
            0 => self.freq_c[i],
            1 => self.freq_c[j],
            _ => self.freq_z[kz],
        }
    }
}

impl<T: FftNum + Float> DpsrSolver<T> {
    /// A solver for an `res^3` grid and Gaussian filter `sigma` (0: no smoothing, the code's
    /// default). Allocates the grid buffers once.
    pub fn new(res: usize, sigma: f64) -> Result<Self, DpsrError> {
        if !(4..=2048).contains(&res) {
            return Err(DpsrError::Resolution(res));
        }
        if !(sigma.is_finite() && sigma >= 0.0) {
            return Err(DpsrError::Sigma(sigma));
        }
        let fft = Fft3::new(res);
        let n = res * res * res;
        let signed = |i: usize| {
            if i <= (res - 1) / 2 {
                i as f64
            } else {
                i as f64 - res as f64
            }
        };
        let g = |k: f64| (-0.5 * (sigma * 2.0 * k / res as f64).powi(2)).exp();
        let freq_c: Vec<f64> = (0..res).map(signed).collect();
        let freq_z: Vec<f64> = (0..fft.nzc).map(|i| i as f64).collect();
        let zero = Complex::new(T::zero(), T::zero());
        let spectrum_len = fft.spectrum_len();
        let mut op = Operator {
            r: res,
            gauss_c: freq_c.iter().map(|&k| cast(g(k))).collect(),
            gauss_z: freq_z.iter().map(|&k| cast(g(k))).collect(),
            freq_c: freq_c.into_iter().map(cast).collect(),
            freq_z: freq_z.into_iter().map(cast).collect(),
            fft,
            table: None,
        };
        if res <= TABLE_MAX_RES {
            let nzc = op.fft.nzc;
            op.table = Some(
                (0..spectrum_len)
                    .into_par_iter()
                    .map(|n| op.kernel((n / nzc) % res, n / (res * nzc), n % nzc))
                    .collect(),
            );
        }
        Ok(Self {
            op,
            real: vec![T::zero(); n],
            half: vec![zero; spectrum_len],
            spec: vec![zero; spectrum_len],
            phi: vec![T::zero(); n],
            keep: None,
            blended: Vec::new(),
            buckets: PlaneBuckets::new(),
            sampled_rows: Vec::new(),
            saved: None,
        })
    }

    /// Shift (mean of the raw solve at the points) and corner value before scaling, of the last
    /// successful forward.
    pub fn shift_and_corner(&self) -> Option<(T, T)> {
        self.saved.as_ref().map(|s| (s.shift, s.corner))
    }

    /// Grid resolution R.
    pub fn res(&self) -> usize {
        self.op.r
    }

    /// Sets (or clears) the surface-prior blend weights `keep` (see [`prior::surface_prior_keep`]).
    pub fn set_surface_prior(&mut self, keep: Option<Vec<T>>) -> Result<(), DpsrError> {
        if let Some(k) = &keep {
            if k.len() != self.phi.len() {
                return Err(DpsrError::LengthMismatch {
                    what: "surface prior",
                    expected: self.phi.len(),
                    got: k.len(),
                });
            }
        }
        self.blended = if keep.is_some() {
            vec![T::zero(); self.phi.len()]
        } else {
            Vec::new()
        };
        self.keep = keep;
        Ok(())
    }

    fn check(&self, points: &[[T; 3]], vectors: &[[T; 3]]) -> Result<(), DpsrError> {
        if points.is_empty() {
            return Err(DpsrError::EmptyPoints);
        }
        if vectors.len() != points.len() {
            return Err(DpsrError::LengthMismatch {
                what: "vectors",
                expected: points.len(),
                got: vectors.len(),
            });
        }
        for (index, (p, v)) in points.iter().zip(vectors).enumerate() {
            if !p.iter().chain(v).all(|x| x.is_finite()) {
                return Err(DpsrError::NonFinite { index });
            }
            if !p.iter().all(|&x| x >= T::zero() && x <= T::one()) {
                return Err(DpsrError::OutsideUnitCube { index });
            }
        }
        Ok(())
    }

    /// Solves for the field of `points` (in `[0, 1]^3`) with vectors `w n`; returns it (layout
    /// `(i R + j) R + k`). Keeps what the backward needs.
    pub fn forward(&mut self, points: &[[T; 3]], vectors: &[[T; 3]]) -> Result<&[T], DpsrError> {
        self.saved = None;
        self.check(points, vectors)?;
        let op = &self.op;
        let (r, nzc) = (op.r, op.fft.nzc);
        self.buckets.build(points, vectors, r);
        self.spec
            .par_iter_mut()
            .for_each(|c| *c = Complex::new(T::zero(), T::zero()));
        for d in 0..3 {
            tracing::trace_span!("dpsr_scatter")
                .in_scope(|| scatter(&self.buckets, d, None, r, &mut self.real));
            tracing::trace_span!("dpsr_fft_forward").in_scope(|| {
                op.fft.forward(
                    &mut self.real,
                    &mut self.half,
                    &mut self.spec,
                    |j, lines, out| {
                        op.each_bin(j, |i, kz, kernel| {
                            let s = kernel * op.omega(d, i, j, kz);
                            let v = lines[kz * r + i];
                            // (-i s) (a + i b) = s b - i s a
                            let o = &mut out[i * nzc + kz];
                            o.re = o.re + s * v.im;
                            o.im = o.im - s * v.re;
                        });
                    },
                )
            })?;
        }
        tracing::trace_span!("dpsr_fft_inverse").in_scope(|| self.spec_to_phi())?;
        self.normalise(points)?;
        Ok(self.field())
    }

    /// The transforms of one forward alone (three forward real 3D FFTs of a grid with no zero
    /// row, so none is pruned, and one inverse, on the solver's buffers, no scatter or spectral
    /// multiply): the floor of the solve's cost on a dense grid, for benchmarks. Leaves the
    /// solver without a saved forward.
    pub fn transforms_only(&mut self) -> Result<(), DpsrError> {
        self.saved = None;
        for _ in 0..3 {
            self.real
                .par_iter_mut()
                .enumerate()
                .for_each(|(n, v)| *v = cast(1.0 + (n % 7) as f64));
            self.real_to_spec()?;
        }
        self.spec_to_phi()?;
        Ok(())
    }

    /// `spec = rfftn(real)`, unfiltered.
    fn real_to_spec(&mut self) -> Result<(), FftError> {
        let fft = &self.op.fft;
        fft.forward(
            &mut self.real,
            &mut self.half,
            &mut self.spec,
            |_, lines, out| fft.store_lines(lines, out),
        )
    }

    /// `phi = irfftn(spec)`.
    fn spec_to_phi(&mut self) -> Result<(), FftError> {
        let (fft, spec) = (&self.op.fft, &self.spec);
        fft.inverse(
            |j, lines| fft.load_lines(spec, j, lines),
            &mut self.half,
            &mut self.phi,
            None,
        )
    }

    /// The field of the last forward (blended with the prior if one is set).
    pub fn field(&self) -> &[T] {
        if self.keep.is_some() {
            &self.blended
        } else {
            &self.phi
        }
    }

    /// Step 3 (and 4) of the module docs, in place on `self.phi` (raw solve on entry).
    fn normalise(&mut self, points: &[[T; 3]]) -> Result<(), DpsrError> {
        let phi = &self.phi;
        // Summed in bucket order (the cells of the forward's points), in fixed chunks.
        let partial: Vec<T> = self
            .buckets
            .cells
            .par_chunks(SUM_CHUNK)
            .map(|c| {
                c.iter()
                    .fold(T::zero(), |acc, cell| acc + sample(phi, cell))
            })
            .collect();
        let shift =
            partial.into_iter().fold(T::zero(), |a, b| a + b) / cast::<T>(points.len() as f64);
        let corner = self.phi[0] - shift;
        if !(corner.is_finite() && corner != T::zero()) {
            return Err(DpsrError::Degenerate);
        }
        let scale = cast::<T>(0.5) / corner;
        self.phi
            .par_iter_mut()
            .for_each(|v| *v = (*v - shift) * scale);
        if let Some(keep) = &self.keep {
            let half = cast::<T>(0.5);
            self.blended
                .par_iter_mut()
                .zip(&self.phi)
                .zip(keep)
                .for_each(|((b, &p), &k)| *b = k * p + (T::one() - k) * half);
        }
        self.saved = Some(Saved { shift, corner });
        Ok(())
    }

    /// Gradients w.r.t. the points and vectors of the last forward, given `dL/dphi` for the
    /// returned field. `points` and `vectors` must be the forward's inputs.
    pub fn backward(
        &mut self,
        points: &[[T; 3]],
        vectors: &[[T; 3]],
        grad_phi: &[T],
    ) -> Result<DpsrGrads<T>, DpsrError> {
        let Some(Saved { shift: _, corner }) = self.saved else {
            return Err(DpsrError::NoForward);
        };
        self.check(points, vectors)?;
        if grad_phi.len() != self.phi.len() {
            return Err(DpsrError::LengthMismatch {
                what: "field gradient",
                expected: self.phi.len(),
                got: grad_phi.len(),
            });
        }
        let op = &self.op;
        let (r, nzc) = (op.r, op.fft.nzc);
        let np = points.len();
        let keep = self.keep.as_deref();
        let geff = |n: usize| keep.map_or(grad_phi[n], |k| k[n] * grad_phi[n]);
        // phi = 0.5 q / c, q = r - s, c = q[0]: gc = -sum(g phi) / c.
        let phi = &self.phi;
        let gphi_sum: T = (0..phi.len())
            .into_par_iter()
            .fold_chunks(1 << 16, || T::zero(), |a, n| a + geff(n) * phi[n])
            .collect::<Vec<T>>()
            .into_iter()
            .fold(T::zero(), |a, b| a + b);
        let gc = -gphi_sum / corner;
        let half_over_c = cast::<T>(0.5) / corner;
        // gs = -sum(gq) = -(0.5/c sum(g) + gc).
        let gsum: T = (0..phi.len())
            .into_par_iter()
            .fold_chunks(1 << 16, || T::zero(), |a, n| a + geff(n))
            .collect::<Vec<T>>()
            .into_iter()
            .fold(T::zero(), |a, b| a + b);
        let gs = -(half_over_c * gsum + gc);
        let gs_per_point = gs / cast::<T>(np as f64);
        // dL/dr = gq + (gs / P) scatter(1 at points).
        self.buckets.build(points, vectors, r);
        scatter(&self.buckets, 0, Some(gs_per_point), r, &mut self.real);
        self.real
            .par_iter_mut()
            .enumerate()
            .for_each(|(n, v)| *v = *v + half_over_c * geff(n));
        self.real[0] = self.real[0] + gc;
        // dL/dV_d = adjoint solve: forward FFT of dL/dr, conj(m_d), inverse; only sampled at
        // the points, so the inverse computes only the grid rows their corners lie on.
        tracing::trace_span!("dpsr_fft_forward").in_scope(|| self.real_to_spec())?;
        mark_sampled_rows(&self.buckets.cells, r, &mut self.sampled_rows);
        let phi = &self.phi;
        // Position gradient of the shift: grad r(p) = 2 c grad phi(p). The gradients are
        // gathered in bucket order (points sorted by grid plane, so the 8 corner reads of
        // neighbouring points share cache lines) and put back in input order at the end; each
        // point's sums are the same either way.
        let two_c = cast::<T>(2.0) * corner;
        let bucketed = &self.buckets;
        let mut point_grads: Vec<[T; 3]> = bucketed
            .cells
            .par_iter()
            .map(|cell| {
                let g = sample_grad(phi, cell, r).1;
                g.map(|x| gs_per_point * two_c * x)
            })
            .collect();
        let mut vector_grads = vec![[T::zero(); 3]; np];
        let op = &self.op;
        let spec = &self.spec;
        for d in 0..3 {
            tracing::trace_span!("dpsr_fft_inverse").in_scope(|| {
                op.fft.inverse(
                    |j, lines| {
                        op.each_bin(j, |i, kz, kernel| {
                            let s = kernel * op.omega(d, i, j, kz);
                            let v = spec[(j * r + i) * nzc + kz];
                            // (+i s) (a + i b) = -s b + i s a
                            lines[kz * r + i] = Complex::new(-s * v.im, s * v.re);
                        });
                    },
                    &mut self.half,
                    &mut self.real,
                    Some(&self.sampled_rows),
                )
            })?;
            let gv = &self.real;
            point_grads
                .par_iter_mut()
                .zip(vector_grads.par_iter_mut())
                .zip(bucketed.cells.par_iter().zip(&bucketed.vectors))
                .for_each(|((gp, gvec), (cell, v))| {
                    let (val, g) = sample_grad(gv, cell, r);
                    gvec[d] = val;
                    for a in 0..3 {
                        gp[a] = gp[a] + v[d] * g[a];
                    }
                });
        }
        let mut grads = DpsrGrads {
            points: vec![[T::zero(); 3]; np],
            vectors: vec![[T::zero(); 3]; np],
        };
        for (m, &n) in bucketed.order.iter().enumerate() {
            grads.points[n] = point_grads[m];
            grads.vectors[n] = vector_grads[m];
        }
        Ok(grads)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Grids above `TABLE_MAX_RES` evaluate the kernel per bin: both paths must give the same
    /// values in the same order.
    #[test]
    fn tabulated_and_evaluated_kernels_agree_bin_for_bin() {
        for r in [6, 8] {
            let mut solver = DpsrSolver::<f64>::new(r, 1.5).expect("solver");
            let collect = |op: &Operator<f64>| {
                let mut out = Vec::new();
                for j in 0..r {
                    op.each_bin(j, |i, kz, k| out.push((i, kz, k.to_bits())));
                }
                out
            };
            assert!(solver.op.table.is_some());
            let tabulated = collect(&solver.op);
            solver.op.table = None;
            let evaluated = collect(&solver.op);
            assert_eq!(tabulated.len(), r * r * solver.op.fft.nzc);
            assert_eq!(tabulated, evaluated, "R = {r}");
            assert!(tabulated.iter().any(|&(_, _, k)| f64::from_bits(k) != 0.0));
        }
    }
}
