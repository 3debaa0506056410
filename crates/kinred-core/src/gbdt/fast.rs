//! The AVX-512 evaluation of a [`super::TreeEnsemble`]: a compact copy of the trees and two
//! kernels, one for a single sample (trees in vector lanes) and one for blocks of 128 samples
//! (samples in vector lanes). Both give exactly the portable walk's results, bit for bit: the
//! same leaves, added in tree order.
//!
//! **Thresholds as ranks.** Per feature, the distinct thresholds of all splits, sorted:
//! t₀ < t₁ < … < t_{m−1}. A value v gets the rank r(v) = #{j : t_j < v}; then v ≤ t_j ⟺ r(v) ≤ j
//! (if v ≤ t_j, every t_k < v has k < j; if v > t_j, then t₀ … t_j are all below v). A split
//! stores the index j of its threshold and a sample its feature ranks, so a split is one integer
//! comparison, exact. LightGBM bins each feature into at most `max_bin` (255) bins, so m stays
//! small; ranks are found by binary search once per sample and model.
//!
//! **Missing values.** A NaN value reads as 0 (missing type `None`), which is rank r(0). Samples
//! that would take a split's default side (a zero at a `Zero` split's feature, a NaN at a `NaN`
//! or `Zero` split's feature) are left to the portable walk, which implements those rules.
//!
//! **Layout.** One u32 word per tree slot. A split: bits 0–11 the offset of its left child from
//! the tree's first slot (the right child follows it), bits 12–15 the feature, bits 16–30 the
//! threshold index, bit 31 clear. A leaf: bit 31 set, bits 0–30 the index of its value (f64, in
//! a second array). Each tree's slots are contiguous, its root first, children in depth-first
//! order. Limits of this layout (else the portable walk runs): at most 16 features, 32 767
//! distinct thresholds per feature, 4 096 slots per tree.
//!
//! **Single sample** ([`Fast::sum_one`]): 6 vectors of 16 trees. The top three levels of each
//! tree are also stored completed and side by side (`top`), so they cost 7 contiguous loads and
//! 3 blends instead of 3 gathers; below, each iteration steps every unfinished lane down one
//! level with a gather, until all 96 trees reached a leaf; the leaf values are then added in
//! tree order. Measured on 3 × 1000 trees of 31 leaves (this machine): a gather of 16 lanes
//! costs about 2.4 ns whatever its mask and locality, so the kernel is bound by the number of
//! gathers. 6 vectors beat 1, 2, 4 and 8; the completed top of three levels beat none (−13 %)
//! and four; refilling finished lanes with new trees (compress/expand), laying trees out
//! breadth first, aligning them to cache lines and prefetching the next trees were all slower.
//!
//! **Blocks of 128 samples** ([`Fast::sum_block`]): each tree is walked once per block by
//! scalar code carrying a 128-bit mask of the samples at the node; four vector comparisons of
//! the samples' ranks (u16) split the mask, and each non-empty side is visited (a small stack).
//! Consecutive 1 kHz samples mostly stay together, so a block costs little more than one walk
//! per tree; samples in random order are slower but still visit each slot of a tree at most
//! once per block. 128 samples beat 16, 32 and 64 in both orders. A sample's leaf values are
//! added lane-wise, in tree order: exactly the single-sample sum.
//!
//! The kernels are `std::arch` code for AVX-512, run through `crate::isa::dispatch!` like the
//! crate's other kernels; a layout is built only where [`Isa::detect`] found AVX-512. Their
//! loads and gathers are the crate's only `unsafe` outside [`crate::isa`]: every index they use
//! is a slot or value index checked when the layout was built (the layout is immutable
//! afterwards). Other architectures run the portable walk.

#![allow(unsafe_code)]

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

use super::{MissingType, Node, LEAF, ZERO_THRESHOLD};
use crate::isa::{dispatch, Isa};

/// Trees per vector.
const W: usize = 16;
/// Vectors stepped together by [`Fast::sum_one`].
const G: usize = 6;
/// Most features the layout holds (4 bits).
const MAX_FEATURES: usize = 16;
/// Most distinct thresholds per feature (15 bits).
const MAX_CUTS: usize = 0x7FFF;
/// Most slots per tree (12-bit child offsets).
const MAX_SLOTS: usize = 0x1000;
/// Words of a tree's completed top three levels.
const TOP: usize = 7;

/// The compact copy of an ensemble's trees (see the module's documentation).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Fast {
    /// Per feature, the distinct split thresholds in increasing order.
    cuts: Vec<Vec<f64>>,
    /// Features some split treats zeros as missing at (`Zero`), or NaN (`NaN` or `Zero`).
    zero_missing: u32,
    nan_missing: u32,
    /// All trees' slot words; the last slot is a padding leaf of value 0.
    slots: Vec<u32>,
    /// Leaf values; the last one is the padding leaf's 0.
    values: Vec<f64>,
    /// The first slot of each tree, then one vector of padding (the padding leaf's slot).
    bases: Vec<u32>,
    /// The top three levels of every 16 trees, completed (a leaf above level 2 repeated below
    /// itself): for trees 16v … 16v + 15, word j of the breadth-first order (root 0, level one
    /// 1–2, level two 3–6) of tree 16v + l is at `top[(7v + j)·16 + l]`.
    top: Vec<u32>,
    num_trees: usize,
    /// Splits on the longest root-to-leaf path (bounds the stack of [`Fast::sum_block`]).
    max_depth: usize,
}

/// A sample's feature ranks (unused features 0).
pub(crate) type Ranks = [u32; MAX_FEATURES];
/// Samples per block of [`Fast::sum_block`].
pub(crate) const BLOCK_ROWS: usize = 128;
/// 32 lanes of u16 per vector.
const V: usize = BLOCK_ROWS / 32;
/// The ranks of a block of samples, feature by feature: `block[f][k]` is sample k's at f.
pub(crate) type Block = [[u16; BLOCK_ROWS]; MAX_FEATURES];

impl Fast {
    /// The compact copy, or None when the model is outside the layout's limits or the CPU has
    /// no AVX-512 ([`Isa::Avx512`]).
    pub fn build(num_features: usize, nodes: &[Node], leaves: &[f64], roots: &[u32]) -> Option<Fast> {
        if Isa::detect() != Isa::Avx512 || num_features > MAX_FEATURES {
            return None;
        }
        let mut cuts = vec![Vec::new(); num_features];
        let (mut zero_missing, mut nan_missing) = (0u32, 0u32);
        for n in nodes {
            let f = n.feature as usize;
            cuts[f].push(n.threshold);
            match n.missing {
                MissingType::Zero => {
                    zero_missing |= 1 << f;
                    nan_missing |= 1 << f;
                }
                MissingType::NaN => nan_missing |= 1 << f,
                MissingType::None => {}
            }
        }
        for c in &mut cuts {
            c.sort_by(f64::total_cmp);
            c.dedup();
            if c.len() > MAX_CUTS {
                return None;
            }
        }
        let mut slots: Vec<u32> = Vec::new();
        let mut bases = Vec::with_capacity(roots.len() + W * G);
        let mut stack = Vec::new();
        let mut max_depth = 0;
        for &root in roots {
            let base = slots.len();
            bases.push(u32::try_from(base).ok()?);
            slots.push(0);
            stack.push((base, root, 0));
            while let Some((s, link, depth)) = stack.pop() {
                max_depth = max_depth.max(depth);
                if link & LEAF != 0 {
                    slots[s] = link; // LEAF | the leaf's index
                    continue;
                }
                let n = &nodes[link as usize];
                let p = slots.len();
                if p + 2 - base > MAX_SLOTS {
                    return None;
                }
                let j = cuts[n.feature as usize].partition_point(|&t| t < n.threshold) as u32;
                slots[s] = (p - base) as u32 | n.feature << 12 | j << 16;
                slots.extend([0, 0]);
                stack.push((p + 1, n.right, depth + 1));
                stack.push((p, n.left, depth + 1));
            }
        }
        let mut values = leaves.to_vec();
        values.push(0.0);
        let pad = u32::try_from(slots.len()).ok()?;
        if values.len() > LEAF as usize || pad >= i32::MAX as u32 {
            return None;
        }
        slots.push(LEAF | (values.len() - 1) as u32);
        bases.extend([pad; W * G]);
        let vectors = roots.len().div_ceil(W * G) * G;
        let mut top = vec![0u32; vectors * TOP * W];
        for (t, &base) in bases[..vectors * W].iter().enumerate() {
            // the slot at each breadth-first position; below a leaf, the leaf again
            let mut at = [base as usize; TOP];
            for j in 1..TOP {
                let parent = at[(j - 1) / 2];
                let w = slots[parent];
                at[j] = if w & LEAF != 0 { parent } else { base as usize + (w & 0xFFF) as usize + (j - 1) % 2 };
            }
            for (j, &a) in at.iter().enumerate() {
                top[(TOP * (t / W) + j) * W + t % W] = slots[a];
            }
        }
        Some(Fast { cuts, zero_missing, nan_missing, slots, values, bases, top, num_trees: roots.len(), max_depth })
    }

    /// The ranks of sample `x` (at least as many values as features), or None when a value
    /// would take a split's default side (left to the portable walk).
    #[inline]
    pub fn ranks(&self, x: &[f64]) -> Option<Ranks> {
        let mut r = [0u32; MAX_FEATURES];
        for (f, (c, &v)) in self.cuts.iter().zip(x).enumerate() {
            let v = if v.is_nan() {
                if self.nan_missing >> f & 1 != 0 {
                    return None;
                }
                0.0
            } else {
                v
            };
            if self.zero_missing >> f & 1 != 0 && (-ZERO_THRESHOLD..=ZERO_THRESHOLD).contains(&v) {
                return None;
            }
            r[f] = c.partition_point(|&t| t < v) as u32;
        }
        Some(r)
    }

    /// The sum of every tree's leaf for one sample, in tree order.
    pub fn sum_one(&self, ranks: &Ranks) -> f64 {
        one_on(Isa::detect(), self, ranks)
    }

    /// The walk stack [`Fast::sum_block`] needs.
    pub fn new_stack(&self) -> Vec<(u32, u128)> {
        vec![(0, 0); self.max_depth + 2]
    }

    /// The sums of every tree's leaf, in tree order, for the samples of a block whose bit is set
    /// in `active` (the other lanes are 0); `ranks[f][k]` is sample k's rank at feature f;
    /// `stack` comes from [`Fast::new_stack`].
    pub fn sum_block(&self, ranks: &Block, active: u128, stack: &mut [(u32, u128)]) -> [f64; BLOCK_ROWS] {
        block_on(Isa::detect(), self, ranks, active, stack)
    }
}

/// Why the kernels' dispatch never runs its `otherwise`: [`Fast::build`] makes no layout on a
/// CPU without AVX-512.
const ONLY_AVX512: &str = "an AVX-512 tree layout exists only on CPUs with AVX-512";

dispatch! {
    /// [`Fast::sum_one`]: [`sum_one_avx512`].
    fn one_on(isa, m: &Fast, ranks: &Ranks) -> f64 {
        avx512 => sum_one_avx512(m, ranks),
        otherwise => unreachable!("{ONLY_AVX512}"),
    }
}

dispatch! {
    /// [`Fast::sum_block`]: [`sum_block_avx512`] (AVX-512 BW: it compares u16 lanes).
    fn block_on(isa, m: &Fast, ranks: &Block, active: u128, stack: &mut [(u32, u128)]) -> [f64; BLOCK_ROWS] {
        avx512 => sum_block_avx512(m, ranks, active, stack),
        otherwise => unreachable!("{ONLY_AVX512}"),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn sum_one_avx512(m: &Fast, ranks: &Ranks) -> f64 {
    let sp = m.slots.as_ptr() as *const i32;
    let vp = m.values.as_ptr();
    // SAFETY: `ranks` holds 16 u32.
    let rank = unsafe { _mm512_loadu_si512(ranks.as_ptr() as *const _) };
    let leaf_bit = _mm512_set1_epi32(LEAF as i32);
    let offset_mask = _mm512_set1_epi32(0xFFF);
    let one = _mm512_set1_epi32(1);
    let mut sum = 0.0;
    let mut vals = [0.0f64; W * G];
    let mut t = 0;
    while t < m.num_trees {
        let n = (m.num_trees - t).min(W * G);
        let mut base = [_mm512_setzero_si512(); G];
        let mut at = [_mm512_setzero_si512(); G];
        let mut w = [_mm512_setzero_si512(); G];
        for g in 0..G {
            // the top three levels from contiguous words: a load per breadth-first position
            // and a blend per level instead of a gather per level
            let v = t / W + g;
            let word = |j: usize| {
                // SAFETY: `top` holds TOP·16 words for every vector of trees up to the padded
                // count (a multiple of G vectors), so vector v < that count has all of them.
                unsafe { _mm512_loadu_si512(m.top.as_ptr().add((TOP * v + j) * W) as *const _) }
            };
            let right = |w: __m512i| {
                _mm512_cmpgt_epu32_mask(
                    _mm512_permutexvar_epi32(_mm512_srli_epi32::<12>(w), rank),
                    _mm512_srli_epi32::<16>(w),
                )
            };
            let w0 = word(0);
            let r0 = right(w0);
            let w1 = _mm512_mask_blend_epi32(r0, word(1), word(2));
            let r1 = right(w1);
            let left2 = _mm512_mask_blend_epi32(r1, word(3), word(4));
            let right2 = _mm512_mask_blend_epi32(r1, word(5), word(6));
            w[g] = _mm512_mask_blend_epi32(r0, left2, right2);
            // SAFETY: `bases` has W·G padding entries after the last tree, so 16 entries from
            // any tree index below `num_trees` exist.
            base[g] = unsafe { _mm512_loadu_si512(m.bases.as_ptr().add(t + W * g) as *const _) };
            at[g] = base[g];
        }
        loop {
            let mut inner_any = 0u16;
            for g in 0..G {
                let inner = _mm512_testn_epi32_mask(w[g], leaf_bit);
                inner_any |= inner;
                // the rank of each lane's feature (vpermd reads the index's low 4 bits only),
                // against the split's threshold index (bits 16–30; bit 31 is clear at splits)
                let r = _mm512_permutexvar_epi32(_mm512_srli_epi32::<12>(w[g]), rank);
                let right = _mm512_cmpgt_epu32_mask(r, _mm512_srli_epi32::<16>(w[g]));
                let child = _mm512_add_epi32(base[g], _mm512_and_si512(w[g], offset_mask));
                at[g] = _mm512_mask_mov_epi32(at[g], inner, _mm512_mask_add_epi32(child, right, child, one));
                // SAFETY: a split's child offset stays inside its tree (`build` wrote it so).
                w[g] = unsafe { _mm512_mask_i32gather_epi32::<4>(w[g], inner, at[g], sp) };
            }
            if inner_any == 0 {
                break;
            }
        }
        for (g, &wg) in w.iter().enumerate() {
            let leaf = _mm512_andnot_si512(leaf_bit, wg);
            // SAFETY: a leaf word holds a valid value index; `vals` holds W·G values.
            unsafe {
                let lo = _mm512_i32gather_pd::<8>(_mm512_castsi512_si256(leaf), vp);
                let hi = _mm512_i32gather_pd::<8>(_mm512_extracti64x4_epi64::<1>(leaf), vp);
                _mm512_storeu_pd(vals.as_mut_ptr().add(W * g), lo);
                _mm512_storeu_pd(vals.as_mut_ptr().add(W * g + 8), hi);
            }
        }
        for &v in &vals[..n] {
            sum += v;
        }
        t += W * G;
    }
    sum
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw")]
fn sum_block_avx512(m: &Fast, ranks: &Block, active: u128, stack: &mut [(u32, u128)]) -> [f64; BLOCK_ROWS] {
    let mut r = [[_mm512_setzero_si512(); V]; MAX_FEATURES];
    for (v, f) in r.iter_mut().zip(ranks) {
        for (q, vq) in v.iter_mut().enumerate() {
            // SAFETY: each row of `ranks` holds 32·V u16.
            *vq = unsafe { _mm512_loadu_si512(f.as_ptr().add(32 * q) as *const _) };
        }
    }
    let mut acc = [_mm512_setzero_pd(); BLOCK_ROWS / 8];
    for &base in &m.bases[..m.num_trees] {
        let mut vals = [_mm512_setzero_pd(); BLOCK_ROWS / 8];
        stack[0] = (base, active);
        let mut depth = 1;
        while depth > 0 {
            depth -= 1;
            let (at, lanes) = stack[depth];
            let w = m.slots[at as usize];
            if w & LEAF != 0 {
                let v = _mm512_set1_pd(m.values[(w & !LEAF) as usize]);
                for (q, val) in vals.iter_mut().enumerate() {
                    *val = _mm512_mask_mov_pd(*val, (lanes >> (8 * q)) as u8, v);
                }
                continue;
            }
            let thr = _mm512_set1_epi16((w >> 16) as i16);
            let rf = &r[(w >> 12 & 0xF) as usize];
            let mut right = 0u128;
            for (q, rq) in rf.iter().enumerate() {
                right |= (_mm512_mask_cmpgt_epu16_mask((lanes >> (32 * q)) as u32, *rq, thr) as u128) << (32 * q);
            }
            let left = lanes & !right;
            let child = base + (w & 0xFFF);
            // a pending right side per level at most: the stack stays within max_depth + 1
            if right != 0 {
                stack[depth] = (child + 1, right);
                depth += 1;
            }
            if left != 0 {
                stack[depth] = (child, left);
                depth += 1;
            }
        }
        for (a, v) in acc.iter_mut().zip(vals) {
            *a = _mm512_add_pd(*a, v);
        }
    }
    let mut sums = [0.0; BLOCK_ROWS];
    for (q, a) in acc.into_iter().enumerate() {
        // SAFETY: `sums` holds 32 f64.
        unsafe { _mm512_storeu_pd(sums.as_mut_ptr().add(8 * q), a) };
    }
    sums
}
