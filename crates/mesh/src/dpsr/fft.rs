//! The real 3D FFT of an `R^3` periodic grid, axis by axis, parallel over planes.
//!
//! Real grids use the crate layout `(i R + j) R + k`. Forward: a real-to-complex transform along
//! axis 2 (contiguous, `nzc = R/2 + 1` bins) and a complex transform along axis 1, both inside one
//! `i`-plane (one parallel task per plane), into `half` (layout `[i][j][kz]`); then a complex
//! transform along axis 0, one task per `j`, whose result is handed to a *sink* together with its
//! `j`: the spectrum never needs a second full buffer, because the sink multiplies-and-accumulates
//! it (the Poisson solve) or stores it. Spectra are stored transposed, `[j][i][kz]`, so each `j`
//! owns one contiguous chunk. The inverse mirrors it: a *source* fills each `j` line set, an
//! inverse transform along axis 0 writes `half` (`[j][i][kz]`), then per `i`-plane the inverse
//! along axis 1 and the complex-to-real along axis 2 write the real grid.
//!
//! Transforms are unnormalised (numpy's forward; the inverse here lacks numpy's `1/R^3`, which
//! callers apply). Inside a task, lines along a strided axis are transposed into a contiguous
//! scratch so that one batched rustfft call does them all.

use rayon::prelude::*;
use realfft::num_complex::Complex;
use realfft::{ComplexToReal, FftNum, RealFftPlanner, RealToComplex};
use rustfft::{Fft, FftPlanner};
use std::sync::Arc;

/// Why a transform failed (only on internal size mismatches; reported, never a panic).
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("FFT failed: {0}")]
pub struct FftError(pub String);

fn fft_err(e: impl std::fmt::Display) -> FftError {
    FftError(e.to_string())
}

/// Cached plans for one resolution.
pub(crate) struct Fft3<T: FftNum> {
    pub(crate) r: usize,
    pub(crate) nzc: usize,
    r2c: Arc<dyn RealToComplex<T>>,
    c2r: Arc<dyn ComplexToReal<T>>,
    fwd: Arc<dyn Fft<T>>,
    inv: Arc<dyn Fft<T>>,
}

/// Per-task scratch: a transposed line set and the FFT scratch.
struct Scratch<T> {
    lines: Vec<Complex<T>>,
    fft: Vec<Complex<T>>,
    real: Vec<Complex<T>>,
    row: Vec<Complex<T>>,
}

impl<T: FftNum> Fft3<T> {
    pub(crate) fn new(r: usize) -> Self {
        let mut real = RealFftPlanner::<T>::new();
        let mut complex = FftPlanner::<T>::new();
        Self {
            r,
            nzc: r / 2 + 1,
            r2c: real.plan_fft_forward(r),
            c2r: real.plan_fft_inverse(r),
            fwd: complex.plan_fft_forward(r),
            inv: complex.plan_fft_inverse(r),
        }
    }

    /// Length of a spectrum (and of `half`).
    pub(crate) fn spectrum_len(&self) -> usize {
        self.r * self.r * self.nzc
    }

    fn scratch(&self) -> Scratch<T> {
        let zero = Complex::new(T::zero(), T::zero());
        let fft_len = self
            .fwd
            .get_inplace_scratch_len()
            .max(self.inv.get_inplace_scratch_len());
        let real_len = self.r2c.get_scratch_len().max(self.c2r.get_scratch_len());
        Scratch {
            lines: vec![zero; self.r * self.nzc],
            fft: vec![zero; fft_len],
            real: vec![zero; real_len],
            row: vec![zero; self.nzc],
        }
    }

    /// Forward transform of `real` (destroyed; `half` is scratch): for every `j`, the spectrum
    /// lines `lines[kz * R + i]` are passed as `sink(j, lines, out_j)` with `out_j` the `j`-th
    /// chunk (`R nzc` long, for a `[j][i][kz]` spectrum) of `out`.
    pub(crate) fn forward<F>(
        &self,
        real: &mut [T],
        half: &mut [Complex<T>],
        out: &mut [Complex<T>],
        sink: F,
    ) -> Result<(), FftError>
    where
        F: Fn(usize, &[Complex<T>], &mut [Complex<T>]) + Sync,
    {
        let (r, nzc) = (self.r, self.nzc);
        real.par_chunks_mut(r * r)
            .zip(half.par_chunks_mut(r * nzc))
            .try_for_each_init(
                || self.scratch(),
                |s, (rplane, hplane)| -> Result<(), FftError> {
                    // The transform of a zero row is zero, and of a zero plane too: a scattered
                    // grid is mostly zero rows, and their transforms are skipped.
                    let mut plane_is_zero = true;
                    for (row, out) in rplane.chunks_mut(r).zip(hplane.chunks_mut(nzc)) {
                        if row.iter().all(|&x| x == T::zero()) {
                            out.fill(Complex::new(T::zero(), T::zero()));
                            continue;
                        }
                        plane_is_zero = false;
                        self.r2c
                            .process_with_scratch(row, out, &mut s.real)
                            .map_err(fft_err)?;
                    }
                    if plane_is_zero {
                        return Ok(());
                    }
                    transpose(hplane, &mut s.lines, r, nzc);
                    self.fwd.process_with_scratch(&mut s.lines, &mut s.fft);
                    transpose(&s.lines, hplane, nzc, r);
                    Ok(())
                },
            )?;
        let half = &*half;
        out.par_chunks_mut(r * nzc).enumerate().for_each_init(
            || self.scratch(),
            |s, (j, out_j)| {
                let row = |i: usize| &half[(i * r + j) * nzc..(i * r + j + 1) * nzc];
                gather_transposed(row, &mut s.lines, r, nzc);
                self.fwd.process_with_scratch(&mut s.lines, &mut s.fft);
                sink(j, &s.lines, out_j);
            },
        );
        Ok(())
    }

    /// Inverse transform: `source(j, lines)` fills `lines[kz * R + i]` with the spectrum of line
    /// set `j`; the result (unnormalised) goes to `real`. `half` is scratch. With `rows` (one
    /// flag per real row `(i, j)`, layout `i R + j`), only the flagged rows are computed (the
    /// last two passes skip the rest, a plane at a time where none of its rows is flagged) and
    /// the others are set to NaN, so that a read of one is loud.
    pub(crate) fn inverse<F>(
        &self,
        source: F,
        half: &mut [Complex<T>],
        real: &mut [T],
        rows: Option<&[bool]>,
    ) -> Result<(), FftError>
    where
        F: Fn(usize, &mut [Complex<T>]) + Sync,
    {
        if rows.is_some_and(|m| m.len() != self.r * self.r) {
            return Err(FftError(format!(
                "row mask of {} flags for a {}^3 grid",
                rows.map_or(0, <[bool]>::len),
                self.r
            )));
        }
        let (r, nzc) = (self.r, self.nzc);
        half.par_chunks_mut(r * nzc).enumerate().for_each_init(
            || self.scratch(),
            |s, (j, hj)| {
                source(j, &mut s.lines);
                self.inv.process_with_scratch(&mut s.lines, &mut s.fft);
                transpose(&s.lines, hj, nzc, r);
            },
        );
        let half = &*half;
        let zero = T::zero();
        let nan = T::from_f64(f64::NAN).unwrap_or(zero);
        real.par_chunks_mut(r * r).enumerate().try_for_each_init(
            || self.scratch(),
            |s, (i, rplane)| -> Result<(), FftError> {
                let wanted = rows.map(|m| &m[i * r..(i + 1) * r]);
                if wanted.is_some_and(|w| !w.contains(&true)) {
                    rplane.fill(nan);
                    return Ok(());
                }
                let row = |j: usize| &half[(j * r + i) * nzc..(j * r + i + 1) * nzc];
                gather_transposed(row, &mut s.lines, r, nzc);
                self.inv.process_with_scratch(&mut s.lines, &mut s.fft);
                // Back to rows [j][kz], one j at a time, for the complex-to-real transform.
                let row = &mut s.row;
                for (j, out) in rplane.chunks_mut(r).enumerate() {
                    if wanted.is_some_and(|w| !w[j]) {
                        out.fill(nan);
                        continue;
                    }
                    for (kz, v) in row.iter_mut().enumerate() {
                        *v = s.lines[kz * r + j];
                    }
                    // The c2r transform reads only the real part of the DC and Nyquist bins.
                    row[0].im = zero;
                    if r % 2 == 0 {
                        row[nzc - 1].im = zero;
                    }
                    self.c2r
                        .process_with_scratch(row, out, &mut s.real)
                        .map_err(fft_err)?;
                }
                Ok(())
            },
        )
    }

    /// Stores a line set (`lines[kz * R + i]`, as a sink receives it) into its spectrum chunk
    /// (`out_j[i nzc + kz]`).
    pub(crate) fn store_lines(&self, lines: &[Complex<T>], out_j: &mut [Complex<T>]) {
        transpose(lines, out_j, self.nzc, self.r);
    }

    /// Loads line set `j` of a `[j][i][kz]` spectrum into `lines[kz * R + i]` (a source's
    /// layout).
    pub(crate) fn load_lines(&self, spec: &[Complex<T>], j: usize, lines: &mut [Complex<T>]) {
        let chunk = self.r * self.nzc;
        transpose(&spec[j * chunk..(j + 1) * chunk], lines, self.r, self.nzc);
    }
}

/// Side of the square blocks the transposes copy at a time: 16 complex f32 are two cache
/// lines, so a block's reads and writes both stay in a few dozen lines.
const BLOCK: usize = 16;

/// `dst[c * rows + r] = src[r * cols + c]` for a `rows x cols` matrix.
fn transpose<T: Copy>(src: &[T], dst: &mut [T], rows: usize, cols: usize) {
    gather_transposed(|r| &src[r * cols..(r + 1) * cols], dst, rows, cols);
}

/// `dst[c * rows + r] = row(r)[c]` for `r < rows`, `c < cols` (each `row(r)` at least `cols`
/// long), copied in [`BLOCK`]-square blocks: the strided writes of a plain row-by-row copy
/// touch a new cache line per element.
fn gather_transposed<'a, T: Copy + 'a>(
    row: impl Fn(usize) -> &'a [T],
    dst: &mut [T],
    rows: usize,
    cols: usize,
) {
    for r0 in (0..rows).step_by(BLOCK) {
        let r1 = (r0 + BLOCK).min(rows);
        for c0 in (0..cols).step_by(BLOCK) {
            let c1 = (c0 + BLOCK).min(cols);
            for r in r0..r1 {
                for (c, &v) in row(r)[c0..c1].iter().enumerate() {
                    dst[(c0 + c) * rows + r] = v;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use scene::rng::SplitMix64;

    /// A grid that is zero except for a few rows, one of its planes entirely zero.
    fn sparse_grid(r: usize, rng: &mut SplitMix64) -> Vec<f64> {
        let mut g = vec![0.0; r * r * r];
        for (i, j) in [(0, 1), (2, 2), (2, 5), (r - 1, 0)] {
            for k in 0..r {
                g[(i * r + j) * r + k] = rng.next_f64() - 0.5;
            }
        }
        g
    }

    #[test]
    fn forward_of_a_sparse_grid_matches_a_direct_dft() {
        let r = 6;
        let fft = Fft3::<f64>::new(r);
        let nzc = fft.nzc;
        let mut rng = SplitMix64::new(7);
        let grid = sparse_grid(r, &mut rng);
        let mut real = grid.clone();
        let zero = Complex::new(0.0, 0.0);
        let mut half = vec![zero; fft.spectrum_len()];
        let mut spec = vec![zero; fft.spectrum_len()];
        fft.forward(&mut real, &mut half, &mut spec, |_, lines, out| {
            fft.store_lines(lines, out);
        })
        .expect("transform");
        let tau = std::f64::consts::TAU;
        for j in 0..r {
            for i in 0..r {
                for kz in 0..nzc {
                    let mut want = zero;
                    for (n, &x) in grid.iter().enumerate() {
                        let (a, b, c) = (n / (r * r), (n / r) % r, n % r);
                        let phase = -tau * ((i * a + j * b + kz * c) as f64) / r as f64;
                        want += Complex::new(phase.cos(), phase.sin()) * x;
                    }
                    let got = spec[(j * r + i) * nzc + kz];
                    assert!(
                        (got - want).norm() < 1e-12,
                        "({i}, {j}, {kz}): {got} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn inverse_with_a_row_mask_computes_exactly_the_flagged_rows() {
        let r = 8;
        let fft = Fft3::<f64>::new(r);
        let mut rng = SplitMix64::new(11);
        let spec: Vec<Complex<f64>> = (0..fft.spectrum_len())
            .map(|_| Complex::new(rng.next_f64() - 0.5, rng.next_f64() - 0.5))
            .collect();
        let source = |j: usize, lines: &mut [Complex<f64>]| fft.load_lines(&spec, j, lines);
        let mut half = vec![Complex::new(0.0, 0.0); fft.spectrum_len()];
        let (mut full, mut masked) = (vec![0.0; r * r * r], vec![0.0; r * r * r]);
        fft.inverse(source, &mut half, &mut full, None)
            .expect("transform");
        // Plane 3 has no flagged row; the others a few.
        let rows: Vec<bool> = (0..r * r).map(|n| n / r != 3 && (n * 7) % 5 == 0).collect();
        fft.inverse(source, &mut half, &mut masked, Some(&rows))
            .expect("transform");
        for (n, (&a, &b)) in full.iter().zip(&masked).enumerate() {
            if rows[n / r] {
                assert_eq!(a.to_bits(), b.to_bits(), "node {n}");
            } else {
                assert!(b.is_nan(), "node {n} of an unflagged row: {b}");
            }
        }
        let short = vec![true; r];
        assert!(fft
            .inverse(source, &mut half, &mut masked, Some(&short))
            .is_err());
    }
}
