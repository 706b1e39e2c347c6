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
                    for (row, out) in rplane.chunks_mut(r).zip(hplane.chunks_mut(nzc)) {
                        self.r2c
                            .process_with_scratch(row, out, &mut s.real)
                            .map_err(fft_err)?;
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
                for i in 0..r {
                    let row = &half[(i * r + j) * nzc..(i * r + j + 1) * nzc];
                    for (kz, &v) in row.iter().enumerate() {
                        s.lines[kz * r + i] = v;
                    }
                }
                self.fwd.process_with_scratch(&mut s.lines, &mut s.fft);
                sink(j, &s.lines, out_j);
            },
        );
        Ok(())
    }

    /// Inverse transform: `source(j, lines)` fills `lines[kz * R + i]` with the spectrum of line
    /// set `j`; the result (unnormalised) goes to `real`. `half` is scratch.
    pub(crate) fn inverse<F>(
        &self,
        source: F,
        half: &mut [Complex<T>],
        real: &mut [T],
    ) -> Result<(), FftError>
    where
        F: Fn(usize, &mut [Complex<T>]) + Sync,
    {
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
        real.par_chunks_mut(r * r).enumerate().try_for_each_init(
            || self.scratch(),
            |s, (i, rplane)| -> Result<(), FftError> {
                for j in 0..r {
                    let row = &half[(j * r + i) * nzc..(j * r + i + 1) * nzc];
                    for (kz, &v) in row.iter().enumerate() {
                        s.lines[kz * r + j] = v;
                    }
                }
                self.inv.process_with_scratch(&mut s.lines, &mut s.fft);
                // Back to rows [j][kz], one j at a time, for the complex-to-real transform.
                let row = &mut s.row;
                for (j, out) in rplane.chunks_mut(r).enumerate() {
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
}

/// `dst[c * rows + r] = src[r * cols + c]` for a `rows x cols` matrix.
fn transpose<T: Copy>(src: &[T], dst: &mut [T], rows: usize, cols: usize) {
    for (r, line) in src.chunks(cols).take(rows).enumerate() {
        for (c, &v) in line.iter().enumerate() {
            dst[c * rows + r] = v;
        }
    }
}
