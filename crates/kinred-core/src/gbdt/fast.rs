//! The vector evaluation of a [`super::TreeEnsemble`] on AVX-512 and on AVX2 + FMA: a compact
//! copy of the trees and two kernels per instruction set, one for a single sample (trees in
//! vector lanes) and one for blocks of 128 samples (samples in vector lanes). All give exactly
//! the portable walk's results, bit for bit: the same leaves, added in tree order.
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
//! **AVX-512, single sample** ([`sum_one_avx512`]): 6 vectors of 16 trees. The top three levels of each
//! tree are also stored completed and side by side (`top`), so they cost 7 contiguous loads and
//! 3 blends instead of 3 gathers; below, each iteration steps every unfinished lane down one
//! level with a gather, until all 96 trees reached a leaf; the leaf values are then added in
//! tree order. Measured on 3 × 1000 trees of 31 leaves (this machine): a gather of 16 lanes
//! costs about 2.4 ns whatever its mask and locality, so the kernel is bound by the number of
//! gathers. 6 vectors beat 1, 2, 4 and 8; the completed top of three levels beat none (−13 %)
//! and four; refilling finished lanes with new trees (compress/expand), laying trees out
//! breadth first, aligning them to cache lines and prefetching the next trees were all slower.
//!
//! **AVX-512, blocks of 128 samples** ([`sum_block_avx512`]): each tree is walked once per block by
//! scalar code carrying a 128-bit mask of the samples at the node; four vector comparisons of
//! the samples' ranks (u16) split the mask, and each non-empty side is visited (a small stack).
//! Consecutive 1 kHz samples mostly stay together, so a block costs little more than one walk
//! per tree; samples in random order are slower but still visit each slot of a tree at most
//! once per block. 128 samples beat 16, 32 and 64 in both orders. A sample's leaf values are
//! added lane-wise, in tree order: exactly the single-sample sum.
//!
//! **AVX2 + FMA** (8 lanes of 32 bits, no masks in registers, no u16 compare to a mask, no
//! compress). Single sample ([`sum_one_avx2`]): 6 vectors of 8 trees (48 trees in flight) read
//! the same completed top levels, then step down with masked gathers (the mask is the words'
//! own sign bit, so finished lanes keep their leaf); the rank of each lane's feature is one
//! `vpermd` up to 8 features, two and a blend up to 16. On Zen 3 (no AVX-512) scalar lanes
//! refilled with the next tree, vectors repacked with the unfinished trees after each level,
//! scalar loads in place of the gather and 3, 4 or 12 vectors in flight were each slower or no
//! faster than this (benches/README.md, issue 18). Blocks of 128 ([`sum_block_avx2`]): no
//! data-dependent branch at all. Every sample carries its slot offset in the tree in a u16 lane
//! (8 vectors of 16); the tree's splits are visited in slot order, parents before children, and
//! at each split the lanes standing there move to its left child or the next slot (its right)
//! by one compare, one equality and one blend. Slots a block never reaches cost the same as the
//! others, so time order and shuffled order cost about the same. The samples' leaf values are
//! then gathered from a per-slot value array into four-lane f64 sums, tree after tree: the
//! same additions, in the same order, as the single sample's scalar sum.
//!
//! The kernels are `std::arch` code, run through `crate::isa::dispatch!` like the crate's
//! other kernels; a layout is built only for an instruction set [`Isa::detect`] found (the
//! widest by default, a narrower one through `TreeEnsemble::with_isa`). Their loads and gathers
//! are the crate's only `unsafe` outside [`crate::isa`]: every index they use is a slot or
//! value index checked when the layout was built (the layout is immutable afterwards). Other
//! architectures and the baseline run the portable walk.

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
    /// The kernels' instruction set: AVX2 + FMA or AVX-512 (checked available by `build`).
    isa: Isa,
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
    /// For the AVX2 block kernel (empty otherwise): every tree's splits in slot order (parents
    /// before children), one word each: bits 0–11 its slot's offset in the tree, 16–27 its
    /// left child's, 32–35 the feature, 48–62 the threshold index; tree t's are
    /// `splits[split_starts[t]..split_starts[t + 1]]`.
    splits: Vec<u64>,
    split_starts: Vec<u32>,
    /// For the AVX2 block kernel (empty otherwise): per slot its leaf's value, 0 at splits.
    slot_values: Vec<f64>,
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
    /// The compact copy for the kernels of `isa` (AVX2 + FMA or AVX-512), or None when the
    /// model is outside the layout's limits, `isa` has no kernels here (baseline) or the CPU
    /// cannot run it.
    pub fn build(isa: Isa, num_features: usize, nodes: &[Node], leaves: &[f64], roots: &[u32]) -> Option<Fast> {
        if isa == Isa::Baseline || !isa.is_available() || num_features > MAX_FEATURES {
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
        let (mut splits, mut split_starts, mut slot_values) = (Vec::new(), Vec::new(), Vec::new());
        if isa == Isa::Avx2Fma {
            split_starts.push(0);
            for t in 0..roots.len() {
                let (base, end) = (bases[t] as usize, bases[t + 1] as usize);
                for (offset, &w) in slots[base..end].iter().enumerate() {
                    if w & LEAF == 0 {
                        let (child, feature, j) = (w & 0xFFF, w >> 12 & 0xF, w >> 16);
                        splits.push(
                            offset as u64 | u64::from(child) << 16 | u64::from(feature) << 32 | u64::from(j) << 48,
                        );
                    }
                }
                split_starts.push(u32::try_from(splits.len()).ok()?);
            }
            slot_values =
                slots.iter().map(|&w| if w & LEAF != 0 { values[(w & !LEAF) as usize] } else { 0.0 }).collect();
        }
        Some(Fast {
            isa,
            cuts,
            zero_missing,
            nan_missing,
            slots,
            values,
            bases,
            top,
            num_trees: roots.len(),
            max_depth,
            splits,
            split_starts,
            slot_values,
        })
    }

    /// The instruction set of the kernels this copy is evaluated with.
    pub fn isa(&self) -> Isa {
        self.isa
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
        one_on(self.isa, self, ranks)
    }

    /// Writes sample `k`'s ranks into column `k` of a block.
    #[inline(always)]
    pub fn set_ranks(&self, block: &mut Block, k: usize, r: &Ranks) {
        for (column, &v) in block.iter_mut().zip(r) {
            column[k] = v as u16;
        }
    }

    /// The walk stack [`Fast::sum_block`] needs.
    pub fn new_stack(&self) -> Vec<(u32, u128)> {
        vec![(0, 0); self.max_depth + 2]
    }

    /// The sums of every tree's leaf, in tree order, for the samples of a block whose bit is set
    /// in `active` (the other lanes are unspecified); `ranks[f][k]` is sample k's rank at feature f;
    /// `stack` comes from [`Fast::new_stack`].
    /// `ranks` is filled by [`Fast::set_ranks`].
    pub fn sum_block(&self, ranks: &Block, active: u128, stack: &mut [(u32, u128)]) -> [f64; BLOCK_ROWS] {
        block_on(self.isa, self, ranks, active, stack)
    }
}

/// Why the kernels' dispatch never runs its `otherwise`: [`Fast::build`] makes no layout for an
/// instruction set the CPU lacks, nor for the baseline.
const ONLY_VECTOR: &str = "a tree layout exists only for AVX2 or AVX-512, on CPUs that have it";

dispatch! {
    /// [`Fast::sum_one`]: [`sum_one_avx2`] (one permute per rank lookup up to 8 features, two
    /// beyond) or [`sum_one_avx512`].
    fn one_on(isa, m: &Fast, ranks: &Ranks) -> f64 {
        avx2 => if m.cuts.len() <= 8 { sum_one_avx2::<false>(m, ranks) } else { sum_one_avx2::<true>(m, ranks) },
        avx512 => sum_one_avx512(m, ranks),
        otherwise => unreachable!("{ONLY_VECTOR}"),
    }
}

dispatch! {
    /// [`Fast::sum_block`]: [`sum_block_avx2`] or [`sum_block_avx512`] (AVX-512 BW: it compares
    /// u16 lanes).
    fn block_on(isa, m: &Fast, ranks: &Block, active: u128, stack: &mut [(u32, u128)]) -> [f64; BLOCK_ROWS] {
        avx2 => sum_block_avx2(m, ranks, active, stack),
        avx512 => sum_block_avx512(m, ranks, active, stack),
        otherwise => unreachable!("{ONLY_VECTOR}"),
    }
}

/// Trees per AVX2 vector.
const W2: usize = 8;
/// AVX2 vectors stepped together by [`sum_one_avx2`] (W2·G2 must divide W·G, the padding).
const G2: usize = 6;

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn sum_one_avx2<const WIDE: bool>(m: &Fast, ranks: &Ranks) -> f64 {
    const { assert!((W * G).is_multiple_of(W2 * G2)) };
    let sp = m.slots.as_ptr() as *const i32;
    // SAFETY: `ranks` holds 16 u32.
    let (lo, hi) = unsafe {
        (_mm256_loadu_si256(ranks.as_ptr() as *const _), _mm256_loadu_si256(ranks.as_ptr().add(8) as *const _))
    };
    // the rank of each lane's feature (bits 12–15; vpermd reads the index's low 3 bits), and
    // beyond 8 features a blend on bit 15 (shifted to the sign bit)
    let rank_of = |w: __m256i| {
        let f = _mm256_srli_epi32::<12>(w);
        let r = _mm256_permutevar8x32_epi32(lo, f);
        if WIDE {
            let r_hi = _mm256_permutevar8x32_epi32(hi, f);
            let bit3 = _mm256_castsi256_ps(_mm256_slli_epi32::<16>(w));
            _mm256_castps_si256(_mm256_blendv_ps(_mm256_castsi256_ps(r), _mm256_castsi256_ps(r_hi), bit3))
        } else {
            r
        }
    };
    // all ones in the lanes that go right: ranks and threshold indices are below 2^15, so the
    // signed comparison is exact
    let right_of = |w: __m256i| _mm256_cmpgt_epi32(rank_of(w), _mm256_srli_epi32::<16>(w));
    let offset_mask = _mm256_set1_epi32(0xFFF);
    let ones = _mm256_set1_epi32(-1);
    let mut sum = 0.0;
    // the previous group's leaves: their values are added, in tree order, while this group's
    // gathers run (the additions are one dependent chain; interleaved, they overlap the walk)
    let mut words = [0u32; W2 * G2];
    let (mut added, mut pending) = (0, 0);
    let mut t = 0;
    while t < m.num_trees {
        let n = (m.num_trees - t).min(W2 * G2);
        let mut base = [_mm256_setzero_si256(); G2];
        let mut w = [_mm256_setzero_si256(); G2];
        for g in 0..G2 {
            // trees t + 8g … t + 8g + 7 are one half of the 16 trees of a `top` vector
            let first = t + W2 * g;
            let word = |j: usize| {
                // SAFETY: `top` holds TOP·16 words for every 16 trees up to the count padded to
                // a multiple of W·G, which W2·G2 divides, so these 8 words exist.
                unsafe { _mm256_loadu_si256(m.top.as_ptr().add((TOP * (first / W) + j) * W + first % W) as *const _) }
            };
            let w0 = word(0);
            let r0 = right_of(w0);
            let w1 = _mm256_blendv_epi8(word(1), word(2), r0);
            let r1 = right_of(w1);
            let left2 = _mm256_blendv_epi8(word(3), word(4), r1);
            let right2 = _mm256_blendv_epi8(word(5), word(6), r1);
            w[g] = _mm256_blendv_epi8(left2, right2, r0);
            // SAFETY: `bases` has W·G padding entries after the last tree, and first + 8 is at
            // most num_trees + W·G.
            base[g] = unsafe { _mm256_loadu_si256(m.bases.as_ptr().add(first) as *const _) };
        }
        loop {
            let upto = (added + W2).min(pending);
            while added < upto {
                sum += m.values[(words[added] & !LEAF) as usize];
                added += 1;
            }
            let mut stepped = false;
            for g in 0..G2 {
                // the splits' lanes (bit 31 clear) have the sign bit of `inner` set; a vector
                // whose 8 trees all reached a leaf is not gathered again (a masked-off gather
                // still costs its full time on some CPUs)
                let inner = _mm256_xor_si256(w[g], ones);
                if _mm256_movemask_ps(_mm256_castsi256_ps(inner)) == 0 {
                    continue;
                }
                stepped = true;
                // right: all ones, so subtracting it adds 1 (the right child follows the left)
                let child =
                    _mm256_sub_epi32(_mm256_add_epi32(base[g], _mm256_and_si256(w[g], offset_mask)), right_of(w[g]));
                // SAFETY: a split's child offset stays inside its tree (`build` wrote it so);
                // the leaves' lanes are masked off and not read.
                w[g] = unsafe { _mm256_mask_i32gather_epi32::<4>(w[g], sp, child, inner) };
            }
            if !stepped {
                break;
            }
        }
        for &leaf in &words[added..pending] {
            sum += m.values[(leaf & !LEAF) as usize];
        }
        for (g, wg) in w.iter().enumerate() {
            // SAFETY: `words` holds W2·G2 u32.
            unsafe { _mm256_storeu_si256(words.as_mut_ptr().add(W2 * g) as *mut _, *wg) };
        }
        (added, pending) = (0, n);
        t += W2 * G2;
    }
    for &leaf in &words[added..pending] {
        sum += m.values[(leaf & !LEAF) as usize];
    }
    sum
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn sum_block_avx2(m: &Fast, ranks: &Block, _active: u128, _stack: &mut [(u32, u128)]) -> [f64; BLOCK_ROWS] {
    const Q: usize = BLOCK_ROWS / 16; // 16 u16 lanes per vector
    let mut r = [[_mm256_setzero_si256(); Q]; MAX_FEATURES];
    for (v, f) in r.iter_mut().zip(ranks).take(m.cuts.len()) {
        for (q, vq) in v.iter_mut().enumerate() {
            // SAFETY: each row of `ranks` holds BLOCK_ROWS u16.
            *vq = unsafe { _mm256_loadu_si256(f.as_ptr().add(16 * q) as *const _) };
        }
    }
    let mut sums = [_mm256_setzero_pd(); BLOCK_ROWS / 4];
    for t in 0..m.num_trees {
        // every sample's slot offset in the tree: the root, then at each split in slot order
        // (parents first) the samples there move to its left child or the next (right); no
        // branch depends on the data, and inactive samples walk too (their sums are unused)
        let mut at = [_mm256_setzero_si256(); Q];
        let (first, last) = (m.split_starts[t] as usize, m.split_starts[t + 1] as usize);
        for &split in &m.splits[first..last] {
            let here = _mm256_set1_epi16((split & 0xFFF) as i16);
            let left = _mm256_set1_epi16((split >> 16 & 0xFFF) as i16);
            let thr = _mm256_set1_epi16((split >> 48) as i16);
            let rf = &r[(split >> 32 & 0xF) as usize];
            for (a, rq) in at.iter_mut().zip(rf) {
                // signed u16 comparison is exact: ranks and threshold indices are below 2^15;
                // right is all ones, so subtracting it adds 1
                let right = _mm256_cmpgt_epi16(*rq, thr);
                *a = _mm256_blendv_epi8(*a, _mm256_sub_epi16(left, right), _mm256_cmpeq_epi16(*a, here));
            }
        }
        // SAFETY: the tree's slots start at `bases[t]`, and every offset in `at` is one of its
        // slots (the root or a child written by `build`), so the gathers read its values.
        let values = unsafe { m.slot_values.as_ptr().add(m.bases[t] as usize) };
        for (q, a) in at.iter().enumerate() {
            let lo = _mm256_cvtepu16_epi32(_mm256_castsi256_si128(*a));
            let hi = _mm256_cvtepu16_epi32(_mm256_extracti128_si256::<1>(*a));
            for (k, idx) in [lo, hi].into_iter().enumerate() {
                let s = &mut sums[4 * q + 2 * k..];
                // SAFETY: as above.
                let (v0, v1) = unsafe {
                    (
                        _mm256_i32gather_pd::<8>(values, _mm256_castsi256_si128(idx)),
                        _mm256_i32gather_pd::<8>(values, _mm256_extracti128_si256::<1>(idx)),
                    )
                };
                s[0] = _mm256_add_pd(s[0], v0);
                s[1] = _mm256_add_pd(s[1], v1);
            }
        }
    }
    let mut out = [0.0; BLOCK_ROWS];
    for (q, v) in sums.iter().enumerate() {
        // SAFETY: `out` holds 4·(BLOCK_ROWS / 4) f64.
        unsafe { _mm256_storeu_pd(out.as_mut_ptr().add(4 * q), *v) };
    }
    out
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
