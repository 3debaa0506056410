//! Dimensionality-reduction codecs (the thesis's §2.4 and chapter 4): every sample is sent,
//! in fewer dimensions, and the receiver rebuilds the full vector.
//!
//! - **PCA** (eq. 2.26–2.33): per block of M samples, the mean μ and the basis P (D × d, the d
//!   leading eigenvectors of the block's covariance; fitted in Python by scikit-learn) give the
//!   projections Y = (X − μ) P; the receiver rebuilds X_R = Y Pᵀ + μ. The thesis's eq. 2.33
//!   leaves out + μ, which its eq. 2.26 subtracted; we add it back (X_R = X when d = D).
//! - **Networks** (the stacked autoencoder's encoder and decoder, or the UMAP reconstruction
//!   network after Python's UMAP transform): Y = encoder(X), X_R = decoder(Y).
//!
//! **Bits.** Eq. 4.11 counts 8 bits per transmitted value: N·d projections, plus, for PCA, the
//! basis and the mean of every block (D·d + D values). The honest count comes from a real
//! quantiser ([`quantize_block`]): each block's projections are coded uniformly in 8 bits per
//! dimension over the block's range, the range sent as two f32 per dimension; PCA's basis and
//! mean are sent as f32. The receiver then rebuilds from the dequantised projections and the
//! f32 basis and mean, so the quantisation error is in the reconstruction's HPW-PSNR.

use std::borrow::Cow;

use crate::nn::mlp::Mlp;
use crate::samples::check_samples;
use crate::{Error, Result};

/// Bits per value of eq. 4.11.
pub const EQ_4_11_BITS: u64 = 8;
/// Bits of an f32 (a range bound, a basis or mean value in the quantised count).
pub const F32_BITS: u64 = 32;

/// Y = (X − μ) P for row-major X (N × D), μ (D) and P (D × d, row-major); appended to `out`.
pub fn pca_project(x: &[f64], mean: &[f64], basis: &[f64], d: usize, out: &mut Vec<f64>) -> Result<()> {
    let dim = mean.len();
    check_samples(x, dim, "samples")?;
    check_basis(mean, basis, d)?;
    for row in x.chunks_exact(dim) {
        for c in 0..d {
            let mut acc = 0.0;
            for j in 0..dim {
                acc += (row[j] - mean[j]) * basis[j * d + c];
            }
            out.push(acc);
        }
    }
    Ok(())
}

/// X_R = Y Pᵀ + μ for row-major Y (N × d); appended to `out` (N × D).
pub fn pca_reconstruct(y: &[f64], mean: &[f64], basis: &[f64], d: usize, out: &mut Vec<f64>) -> Result<()> {
    let dim = mean.len();
    check_samples(y, d, "projections")?;
    check_basis(mean, basis, d)?;
    for row in y.chunks_exact(d) {
        for j in 0..dim {
            let mut acc = mean[j];
            for c in 0..d {
                acc += row[c] * basis[j * d + c];
            }
            out.push(acc);
        }
    }
    Ok(())
}

fn check_basis(mean: &[f64], basis: &[f64], d: usize) -> Result<()> {
    if mean.is_empty() || d == 0 || d > mean.len() {
        return Err(Error::config("dims", format!("cannot reduce {} dimensions to {d}", mean.len())));
    }
    if basis.len() != mean.len() * d {
        return Err(Error::Shape(format!("a basis of {} values for {} × {d}", basis.len(), mean.len())));
    }
    if !basis.iter().chain(mean).all(|v| v.is_finite()) {
        return Err(Error::NonFinite { what: "basis or mean", index: 0 });
    }
    Ok(())
}

/// Codes a block's values (row-major n × d) uniformly in `bits` bits per dimension over the
/// dimension's range in the block, the range rounded to f32 as sent; returns the dequantised
/// values (what the receiver has). A constant dimension is exact.
pub fn quantize_block(values: &[f64], d: usize, bits: u32) -> Result<Vec<f64>> {
    check_samples(values, d, "values")?;
    if !(1..=16).contains(&bits) {
        return Err(Error::config("bits", format!("{bits} is outside 1..=16")));
    }
    let levels = ((1u32 << bits) - 1) as f64;
    let mut out = values.to_vec();
    for c in 0..d {
        let col = values.iter().skip(c).step_by(d);
        let (lo, hi) = col.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        if !lo.is_finite() {
            continue; // no rows
        }
        let (lo, hi) = (lo as f32 as f64, hi as f32 as f64);
        let step = (hi - lo) / levels;
        for v in out.iter_mut().skip(c).step_by(d) {
            *v = if step > 0.0 { lo + ((*v - lo) / step).round().clamp(0.0, levels) * step } else { lo };
        }
    }
    Ok(out)
}

/// What a dimensionality-reduction codec did to a whole signal.
#[derive(Debug, Clone, PartialEq)]
pub struct DrtRun {
    /// Row-major N × d: what crossed the network (dequantised when quantised).
    pub embedding: Vec<f64>,
    /// Row-major N × D: what the receiver rebuilt.
    pub reconstruction: Vec<f64>,
    /// Bits by eq. 4.11 (8 per value, PCA's basis and mean included).
    pub bits_eq_4_11: u64,
    /// Bits with the real quantiser (8-bit codes, f32 ranges, f32 basis and mean).
    pub bits_quantized: u64,
}

/// The PCA block codec: `bases[b]` is (μ, P) of block b (blocks of `block` samples, the last one
/// possibly shorter); with `quantize`, the projections are coded in 8 bits per dimension per
/// block and μ, P rounded to f32 before the receiver uses them.
pub fn run_pca(
    x: &[f64],
    dim: usize,
    d: usize,
    block: usize,
    bases: &[(Vec<f64>, Vec<f64>)],
    quantize: bool,
) -> Result<DrtRun> {
    let n = check_samples(x, dim, "samples")?;
    if block == 0 {
        return Err(Error::config("block", "must be at least 1"));
    }
    let nblocks = n.div_ceil(block);
    if bases.len() != nblocks {
        return Err(Error::Shape(format!("{} bases for {nblocks} blocks", bases.len())));
    }
    let mut run = DrtRun {
        embedding: Vec::with_capacity(n * d),
        reconstruction: Vec::with_capacity(n * dim),
        bits_eq_4_11: 0,
        bits_quantized: 0,
    };
    for (xs, (mean, basis)) in x.chunks(block * dim).zip(bases) {
        if mean.len() != dim {
            return Err(Error::Shape(format!("a mean of {} values for {dim}-D samples", mean.len())));
        }
        let rows = (xs.len() / dim) as u64;
        let side = (dim * d + dim) as u64;
        run.bits_eq_4_11 += (rows * d as u64 + side) * EQ_4_11_BITS;
        run.bits_quantized += rows * d as u64 * 8 + (2 * d as u64 + side) * F32_BITS;
        let mut y = Vec::with_capacity(xs.len() / dim * d);
        pca_project(xs, mean, basis, d, &mut y)?;
        if quantize {
            let y = quantize_block(&y, d, 8)?;
            let m32: Vec<f64> = mean.iter().map(|&v| v as f32 as f64).collect();
            let p32: Vec<f64> = basis.iter().map(|&v| v as f32 as f64).collect();
            pca_reconstruct(&y, &m32, &p32, d, &mut run.reconstruction)?;
            run.embedding.extend_from_slice(&y);
        } else {
            pca_reconstruct(&y, mean, basis, d, &mut run.reconstruction)?;
            run.embedding.extend_from_slice(&y);
        }
    }
    Ok(run)
}

/// A network codec: `encoder` (None: `x` is already the embedding, e.g. Python's UMAP
/// transform, and `embedding_dim` its width) then `decoder`, per block of `block` samples for
/// the quantiser.
pub fn run_networks(x: &[f64], encoder: Option<&Mlp>, decoder: &Mlp, block: usize, quantize: bool) -> Result<DrtRun> {
    if block == 0 {
        return Err(Error::config("block", "must be at least 1"));
    }
    let d = decoder.input_size();
    let y: Cow<[f64]> = match encoder {
        Some(e) => {
            if e.output_size() != d {
                return Err(Error::Shape(format!(
                    "the encoder gives {} values, the decoder takes {d}",
                    e.output_size()
                )));
            }
            let mut y = Vec::new();
            e.forward_into(x, &mut y)?;
            Cow::Owned(y)
        }
        None => {
            check_samples(x, d, "embedding")?;
            Cow::Borrowed(x)
        }
    };
    let n = y.len() / d;
    let mut run = DrtRun {
        embedding: Vec::with_capacity(y.len()),
        reconstruction: Vec::with_capacity(n * decoder.output_size()),
        bits_eq_4_11: 0,
        bits_quantized: 0,
    };
    for ys in y.chunks(block * d) {
        let rows = (ys.len() / d) as u64;
        run.bits_eq_4_11 += rows * d as u64 * EQ_4_11_BITS;
        run.bits_quantized += rows * d as u64 * 8 + 2 * d as u64 * F32_BITS;
        let ys = if quantize { quantize_block(ys, d, 8)? } else { ys.to_vec() };
        decoder.forward_into(&ys, &mut run.reconstruction)?;
        run.embedding.extend_from_slice(&ys);
    }
    Ok(run)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pca_round_trip_with_the_full_basis_is_exact_to_rounding() {
        // an orthonormal 2-D basis (rotation by 30°) keeps everything
        let (s, c) = (0.5f64, 0.75f64.sqrt());
        let basis = [c, -s, s, c];
        let mean = [1.0, -2.0];
        let x = [1.0, 2.0, 3.0, -1.0, 0.5, 0.25];
        let mut y = Vec::new();
        pca_project(&x, &mean, &basis, 2, &mut y).unwrap();
        let mut back = Vec::new();
        pca_reconstruct(&y, &mean, &basis, 2, &mut back).unwrap();
        for (a, b) in back.iter().zip(&x) {
            assert!((a - b).abs() < 1e-14);
        }
        assert!(pca_project(&x, &mean, &basis[..3], 2, &mut y).is_err());
        assert!(pca_project(&x, &mean, &basis, 3, &mut y).is_err());
    }

    #[test]
    fn quantiser_error_is_within_half_a_step() {
        let v: Vec<f64> = (0..200).map(|i| (i as f64 * 0.37).sin() * 3.0).collect();
        let q = quantize_block(&v, 2, 8).unwrap();
        for c in 0..2 {
            let col: Vec<f64> = v.iter().skip(c).step_by(2).copied().collect();
            let (lo, hi) = col.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
            let step = (hi - lo) / 255.0;
            for (a, b) in q.iter().skip(c).step_by(2).zip(&col) {
                assert!((a - b).abs() <= step * 0.5 + 1e-6 * hi.abs().max(1.0));
            }
        }
        assert_eq!(quantize_block(&[2.0, 2.0, 2.0], 1, 8).unwrap(), [2.0, 2.0, 2.0]);
        assert!(quantize_block(&[1.0], 1, 0).is_err());
    }

    #[test]
    fn pca_bits() {
        let x: Vec<f64> = (0..30).map(|i| i as f64).collect(); // 10 rows of 3
        let basis = vec![(vec![0.0; 3], vec![1.0, 0.0, 0.0, 1.0, 0.0, 0.0]); 2];
        let run = run_pca(&x, 3, 2, 5, &basis, false).unwrap();
        assert_eq!(run.bits_eq_4_11, 2 * (5 * 2 + 9) * 8);
        assert_eq!(run.bits_quantized, 2 * (5 * 2 * 8 + (4 + 9) * 32));
        assert!(run_pca(&x, 3, 2, 5, &basis[..1], false).is_err());
    }
}
