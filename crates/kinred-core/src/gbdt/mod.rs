//! Gradient-boosted tree ensembles (the thesis's §2.6 and §5.5 force predictor): evaluation of
//! a LightGBM regression model with LightGBM's own decision semantics, loaded from its JSON
//! model dump (`Booster.dump_model()`, [`lightgbm`]).
//!
//! A prediction is the sum of one leaf value per tree, in tree order, in f64 (as LightGBM's
//! `Booster.predict` sums them; divided by the number of trees for an averaged, random-forest
//! model). At a numerical split on feature j with threshold θ (LightGBM's `NumericalDecision`):
//!
//! 1. a NaN value becomes 0 unless the split's missing type is `NaN`;
//! 2. if the missing type is `Zero` and the value is within ±1e-35 (LightGBM's
//!    `kZeroThreshold`, an f32 constant), or the missing type is `NaN` and the value is NaN, the
//!    sample goes to the split's default side (`default_left`);
//! 3. otherwise it goes left iff value ≤ θ.
//!
//! **Two evaluations, the same numbers.** On a CPU with AVX-512 (F and BW) and a model within
//! its limits (16 features, 32 767 distinct thresholds per feature, 4 096 nodes and leaves per
//! tree: LightGBM's defaults are far inside), predictions run the kernels of [`fast`]: each
//! threshold is replaced by its rank among the feature's thresholds, so a split is an integer
//! comparison; a single sample walks 96 trees in vector lanes, a batch walks each tree once per
//! block of 128 samples. Elsewhere, and for samples that need the missing-value rules (2.), the
//! portable walk below runs. Both return bit-identical sums (tested on random ensembles).
//!
//! **Portable layout.** All trees' split nodes live in one array, each node 24 bytes (threshold,
//! feature, flags, two child links), in depth-first order with the left child next to its
//! parent, and all leaf values in a second array; a child link is either a node index or, with
//! the top bit set, a leaf index. A tree is the link of its root (a one-leaf tree's root is a
//! leaf link). A prediction walks [`LANES`] trees side by side so that their memory loads
//! overlap (measured on 3 × 1000 trees of 31 leaves: 2.4× faster than one tree after another).

mod fast;
pub mod force_model;
pub mod lightgbm;

use crate::isa::Isa;
use crate::names::named_enum;
use crate::{Error, Result};

pub use force_model::{ForceModel, FORCE_AXES, FORCE_FEATURES, FORCE_MODEL_FORMAT_VERSION, FORCE_MODEL_KIND};
pub use lightgbm::{LightGbmInfo, GBDT_MAX_FEATURES};

/// LightGBM's `kZeroThreshold` (declared `1e-35f`: an f32 value, compared in f64).
pub const ZERO_THRESHOLD: f64 = 1e-35f32 as f64;

/// A child link with this bit set is a leaf index.
const LEAF: u32 = 1 << 31;

/// Rows per block of a batch prediction.
const BLOCK: usize = 64;

/// Trees walked side by side by a prediction (8: measured best of 1, 8, 16; and better than
/// walking every lane for its group's deepest path with leaves as self-loops, which wastes
/// steps on LightGBM's unbalanced trees).
const LANES: usize = 8;

named_enum! {
    /// How a split treats missing values (LightGBM's `missing_type`, named as in its dumps).
    pub enum MissingType("missing_type") {
        /// NaN is read as 0; no value is missing.
        None = "None",
        /// 0 (|x| ≤ 1e-35) and NaN go to the default side.
        Zero = "Zero",
        /// NaN goes to the default side.
        NaN = "NaN",
    }
}

/// One numerical split.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Node {
    pub threshold: f64,
    pub feature: u32,
    pub default_left: bool,
    pub missing: MissingType,
    pub left: u32,
    pub right: u32,
}

impl Node {
    /// The child a sample with `value` at this node's feature goes to.
    #[inline(always)]
    fn child(&self, value: f64) -> u32 {
        let value = if value.is_nan() && self.missing != MissingType::NaN { 0.0 } else { value };
        let to_default = match self.missing {
            MissingType::None => false,
            MissingType::Zero => (-ZERO_THRESHOLD..=ZERO_THRESHOLD).contains(&value),
            MissingType::NaN => value.is_nan(),
        };
        let left = if to_default { self.default_left } else { value <= self.threshold };
        if left {
            self.left
        } else {
            self.right
        }
    }

    /// [`Node::child`] for a value known not to be NaN: one comparison unless the split treats
    /// zeros as missing.
    #[inline(always)]
    fn child_of_number(&self, value: f64) -> u32 {
        let zero_missing = self.missing == MissingType::Zero && (-ZERO_THRESHOLD..=ZERO_THRESHOLD).contains(&value);
        let left = if zero_missing { self.default_left } else { value <= self.threshold };
        if left {
            self.left
        } else {
            self.right
        }
    }

    /// The child for `value`; `NUMBERS`: the sample has no NaN (the common case, a cheaper test).
    #[inline(always)]
    fn next<const NUMBERS: bool>(&self, value: f64) -> u32 {
        if NUMBERS {
            self.child_of_number(value)
        } else {
            self.child(value)
        }
    }
}

/// A sample's feature values as the walk reads them.
trait Features {
    fn at(&self, feature: u32) -> f64;
}

impl Features for &[f64] {
    #[inline(always)]
    fn at(&self, feature: u32) -> f64 {
        self[feature as usize]
    }
}

/// Up to 8 features in a fixed array: the index is masked, so no bounds check (the features of
/// the splits were checked against the model's feature count when it was built).
impl Features for [f64; 8] {
    #[inline(always)]
    fn at(&self, feature: u32) -> f64 {
        self[(feature & 7) as usize]
    }
}

/// A checked regression tree ensemble, immutable once built; share it behind an `Arc`.
/// Equality compares the trees (not which kernels evaluate them).
#[derive(Debug, Clone)]
pub struct TreeEnsemble {
    num_features: usize,
    nodes: Vec<Node>,
    leaves: Vec<f64>,
    /// The root link of each tree, in LightGBM's order.
    roots: Vec<u32>,
    /// Divide the sum by the number of trees (random-forest mode).
    average: bool,
    /// The compact copy of the trees for the AVX2 or AVX-512 kernels, when the CPU and the
    /// model allow it ([`fast`]).
    fast: Option<fast::Fast>,
}

impl PartialEq for TreeEnsemble {
    fn eq(&self, other: &Self) -> bool {
        (self.num_features, &self.nodes, &self.leaves, &self.roots, self.average)
            == (other.num_features, &other.nodes, &other.leaves, &other.roots, other.average)
    }
}

/// Builds a [`TreeEnsemble`] tree by tree (used by the loader; links are checked at `finish`).
#[derive(Debug, Default)]
pub(crate) struct Builder {
    nodes: Vec<Node>,
    leaves: Vec<f64>,
    roots: Vec<u32>,
}

impl Builder {
    pub fn leaf(&mut self, value: f64) -> u32 {
        self.leaves.push(value);
        (self.leaves.len() - 1) as u32 | LEAF
    }
    /// Reserves a node (its children are set by [`Builder::set_children`]) and returns its link.
    pub fn node(&mut self, threshold: f64, feature: u32, default_left: bool, missing: MissingType) -> u32 {
        self.nodes.push(Node { threshold, feature, default_left, missing, left: u32::MAX, right: u32::MAX });
        (self.nodes.len() - 1) as u32
    }
    pub fn set_children(&mut self, node: u32, left: u32, right: u32) {
        let n = &mut self.nodes[node as usize];
        n.left = left;
        n.right = right;
    }
    pub fn push_root(&mut self, root: u32) {
        self.roots.push(root);
    }
    pub fn counts(&self) -> (usize, usize) {
        (self.nodes.len(), self.leaves.len())
    }
    pub fn finish(self, num_features: usize, average: bool) -> Result<TreeEnsemble> {
        if self.nodes.len() >= LEAF as usize || self.leaves.len() >= LEAF as usize {
            return Err(Error::Shape("tree ensemble: more than 2^31 nodes or leaves".into()));
        }
        for (i, n) in self.nodes.iter().enumerate() {
            for link in [n.left, n.right] {
                let ok = if link & LEAF != 0 {
                    ((link & !LEAF) as usize) < self.leaves.len()
                } else {
                    // children come after their parent in depth-first order: no cycles
                    (link as usize) < self.nodes.len() && link as usize > i
                };
                if !ok {
                    return Err(Error::Shape(format!("tree ensemble: node {i} has a dangling child link")));
                }
            }
            if n.feature as usize >= num_features || !n.threshold.is_finite() {
                return Err(Error::Shape(format!("tree ensemble: node {i} has a bad feature or threshold")));
            }
        }
        if self.leaves.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFinite { what: "leaf values", index: 0 });
        }
        let fast = fast::Fast::build(Isa::detect(), num_features, &self.nodes, &self.leaves, &self.roots);
        Ok(TreeEnsemble { num_features, nodes: self.nodes, leaves: self.leaves, roots: self.roots, average, fast })
    }
}

impl TreeEnsemble {
    /// Features a sample must have (LightGBM's `max_feature_idx + 1`).
    pub fn num_features(&self) -> usize {
        self.num_features
    }
    pub fn num_trees(&self) -> usize {
        self.roots.len()
    }
    /// Split nodes over all trees.
    pub fn num_nodes(&self) -> usize {
        self.nodes.len()
    }
    pub fn num_leaves(&self) -> usize {
        self.leaves.len()
    }
    pub fn is_average(&self) -> bool {
        self.average
    }

    /// This ensemble with the trees of `delta` appended after its own: what the OP side holds
    /// after a model update that shipped only the new trees (LightGBM's continued training adds
    /// trees, it never changes old ones). Both must take the same features; averaged
    /// (random-forest) models are refused, since appending would change their normalisation.
    pub fn extended(&self, delta: &TreeEnsemble) -> Result<TreeEnsemble> {
        if delta.num_features != self.num_features {
            return Err(Error::Shape(format!(
                "the delta takes {} features, the model {}",
                delta.num_features, self.num_features
            )));
        }
        if self.average || delta.average {
            return Err(Error::config("average_output", "averaged (random-forest) models cannot be extended"));
        }
        let (n0, l0) = (self.nodes.len() as u32, self.leaves.len() as u32);
        let shift = |link: u32| if link & LEAF != 0 { link + l0 } else { link + n0 };
        let mut nodes = self.nodes.clone();
        nodes.extend(delta.nodes.iter().map(|n| Node { left: shift(n.left), right: shift(n.right), ..*n }));
        let mut leaves = self.leaves.clone();
        leaves.extend_from_slice(&delta.leaves);
        let mut roots = self.roots.clone();
        roots.extend(delta.roots.iter().map(|&r| shift(r)));
        if nodes.len() >= LEAF as usize || leaves.len() >= LEAF as usize {
            return Err(Error::Shape("tree ensemble: more than 2^31 nodes or leaves".into()));
        }
        let isa = self.isa();
        let fast = fast::Fast::build(isa, self.num_features, &nodes, &leaves, &roots);
        Ok(TreeEnsemble { num_features: self.num_features, nodes, leaves, roots, average: false, fast })
    }

    /// The prediction for one sample of `num_features` values (NaN allowed: a missing value).
    ///
    /// # Panics
    /// When `x` has fewer than `num_features` values (checked calls: [`TreeEnsemble::predict`]).
    #[inline]
    pub fn predict_unchecked(&self, x: &[f64]) -> f64 {
        let x = &x[..self.num_features];
        if let Some(r) = self.fast.as_ref().and_then(|f| f.ranks(x).map(|r| (f, r))) {
            return self.finish(r.0.sum_one(&r.1));
        }
        self.finish(self.portable_sum(x))
    }

    /// The portable walk's sum for one sample (any model, any values).
    #[inline]
    fn portable_sum(&self, x: &[f64]) -> f64 {
        let numbers = !x.iter().any(|v| v.is_nan());
        if x.len() <= 8 {
            let mut x8 = [0.0; 8];
            x8[..x.len()].copy_from_slice(x);
            if numbers {
                self.sum::<true, _>(&x8)
            } else {
                self.sum::<false, _>(&x8)
            }
        } else if numbers {
            self.sum::<true, _>(&x)
        } else {
            self.sum::<false, _>(&x)
        }
    }

    /// A sum of leaves → the prediction (divided by the number of trees for an averaged model).
    #[inline(always)]
    fn finish(&self, sum: f64) -> f64 {
        if self.average && !self.roots.is_empty() {
            sum / self.roots.len() as f64
        } else {
            sum
        }
    }

    /// The instruction set of the kernels predictions run: [`Isa::Avx512`] or
    /// [`Isa::Avx2Fma`] ([`fast`]), or [`Isa::Baseline`] for the portable walk (CPUs without
    /// AVX2, models outside the compact layout's limits, [`TreeEnsemble::portable`]). By default
    /// the widest the CPU has; [`TreeEnsemble::with_isa`] forces a narrower one.
    pub fn isa(&self) -> Isa {
        self.fast.as_ref().map_or(Isa::Baseline, fast::Fast::isa)
    }

    /// Whether predictions run the AVX-512 kernels (`isa() == Isa::Avx512`).
    pub fn uses_avx512(&self) -> bool {
        self.isa() == Isa::Avx512
    }

    /// This ensemble evaluated with the kernels of `isa` (all give the same bits; for
    /// comparisons and benchmarks): [`Isa::Baseline`] is the portable walk. A model outside
    /// the compact layout's limits keeps the portable walk whatever is asked ([`Self::isa`]
    /// says what runs). Error ([`Error::Config`], field `isa`) when the CPU cannot run `isa`.
    pub fn with_isa(mut self, isa: Isa) -> Result<Self> {
        if !isa.is_available() {
            return Err(Error::config("isa", format!("this CPU cannot run the {} kernels", isa.name())));
        }
        self.fast = fast::Fast::build(isa, self.num_features, &self.nodes, &self.leaves, &self.roots);
        Ok(self)
    }

    /// This ensemble evaluated by the portable walk only (`with_isa(Isa::Baseline)`).
    pub fn portable(mut self) -> Self {
        self.fast = None;
        self
    }

    /// The leaves of every tree for `x`, added in tree order. LANES trees are walked side by
    /// side until all reached a leaf: their node loads are independent, so they overlap
    /// instead of waiting on each other.
    #[inline(always)]
    fn sum<const NUMBERS: bool, X: Features>(&self, x: &X) -> f64 {
        let mut sum = 0.0;
        let mut groups = self.roots.chunks_exact(LANES);
        for g in &mut groups {
            self.group_add::<NUMBERS, X>(g, x, &mut sum);
        }
        for &root in groups.remainder() {
            sum += self.leaf_value::<NUMBERS, X>(root, x);
        }
        sum
    }

    /// [`TreeEnsemble::predict_unchecked`] after checking the sample's length.
    pub fn predict(&self, x: &[f64]) -> Result<f64> {
        if x.len() != self.num_features {
            return Err(Error::Shape(format!(
                "the model takes {} features, the sample has {}",
                self.num_features,
                x.len()
            )));
        }
        Ok(self.predict_unchecked(x))
    }

    /// Predictions for N samples (row-major N × `num_features`), appended to `out`.
    pub fn predict_into(&self, samples: &[f64], out: &mut Vec<f64>) -> Result<()> {
        let f = self.num_features;
        if f == 0 || !samples.len().is_multiple_of(f) {
            return Err(Error::Shape(format!("{} values are not whole samples of {f} features", samples.len())));
        }
        let start = out.len();
        out.resize(start + samples.len() / f, 0.0);
        let out = &mut out[start..];
        if let Some(fast) = &self.fast {
            // blocks of 128 samples in vector lanes; a sample that needs the missing-value rules
            // is left out of its block and walked on its own
            let mut stack = fast.new_stack();
            let mut ranks: fast::Block = [[0; fast::BLOCK_ROWS]; 16];
            for (rows, sums) in samples.chunks(fast::BLOCK_ROWS * f).zip(out.chunks_mut(fast::BLOCK_ROWS)) {
                let mut active = 0u128;
                for (k, x) in rows.chunks_exact(f).enumerate() {
                    if let Some(r) = fast.ranks(x) {
                        active |= 1 << k;
                        fast.set_ranks(&mut ranks, k, &r);
                    }
                }
                let block = fast.sum_block(&ranks, active, &mut stack);
                for (k, (sum, x)) in sums.iter_mut().zip(rows.chunks_exact(f)).enumerate() {
                    let raw = if active >> k & 1 != 0 { block[k] } else { self.portable_sum(x) };
                    *sum = self.finish(raw);
                }
            }
            return Ok(());
        }
        // blocks of rows, tree group by tree group: a group's nodes stay in L1 across the
        // block; each row still sums its trees in tree order (the same result as one by one)
        for (rows, sums) in samples.chunks(BLOCK * f).zip(out.chunks_mut(BLOCK)) {
            if rows.iter().any(|v| v.is_nan()) {
                self.block::<false>(rows, sums);
            } else {
                self.block::<true>(rows, sums);
            }
            for sum in sums.iter_mut() {
                *sum = self.finish(*sum);
            }
        }
        Ok(())
    }

    /// A block of rows, tree group by tree group (a group's nodes stay in L1 across the block).
    #[inline(always)]
    fn block<const NUMBERS: bool>(&self, rows: &[f64], sums: &mut [f64]) {
        let f = self.num_features;
        let mut groups = self.roots.chunks_exact(LANES);
        for g in &mut groups {
            for (x, sum) in rows.chunks_exact(f).zip(sums.iter_mut()) {
                self.group_add::<NUMBERS, _>(g, &x, sum);
            }
        }
        for &root in groups.remainder() {
            for (x, sum) in rows.chunks_exact(f).zip(sums.iter_mut()) {
                *sum += self.leaf_value::<NUMBERS, _>(root, &x);
            }
        }
    }

    /// Adds the leaves of the [`LANES`] trees `g` for `x` to `sum` one by one, in tree order
    /// (as LightGBM accumulates them: a pre-summed group would round differently).
    #[inline(always)]
    fn group_add<const NUMBERS: bool, X: Features>(&self, g: &[u32], x: &X, sum: &mut f64) {
        let mut link: [u32; LANES] = std::array::from_fn(|k| g[k]);
        loop {
            let mut inner = false;
            for l in link.iter_mut() {
                if *l & LEAF == 0 {
                    let n = &self.nodes[*l as usize];
                    *l = n.next::<NUMBERS>(x.at(n.feature));
                    inner = true;
                }
            }
            if !inner {
                break;
            }
        }
        for l in link {
            *sum += self.leaves[(l & !LEAF) as usize];
        }
    }

    #[inline(always)]
    fn leaf_value<const NUMBERS: bool, X: Features>(&self, mut link: u32, x: &X) -> f64 {
        while link & LEAF == 0 {
            let n = &self.nodes[link as usize];
            link = n.next::<NUMBERS>(x.at(n.feature));
        }
        self.leaves[(link & !LEAF) as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node(b: &mut Builder, threshold: f64, feature: u32, default_left: bool, missing: MissingType) -> u32 {
        b.node(threshold, feature, default_left, missing)
    }

    /// x0 ≤ 0.5 ? (x1 ≤ -1 ? 1 : 2) : 3, plus a one-leaf tree of 10.
    fn small(missing: MissingType, default_left: bool) -> TreeEnsemble {
        let mut b = Builder::default();
        let root = node(&mut b, 0.5, 0, default_left, missing);
        let inner = node(&mut b, -1.0, 1, false, MissingType::None);
        let (l1, l2, l3) = (b.leaf(1.0), b.leaf(2.0), b.leaf(3.0));
        b.set_children(inner, l1, l2);
        b.set_children(root, inner, l3);
        b.push_root(root);
        let single = b.leaf(10.0);
        b.push_root(single);
        b.finish(2, false).unwrap()
    }

    #[test]
    fn decisions_follow_lightgbm() {
        let m = small(MissingType::None, false);
        assert_eq!(m.predict(&[0.5, -1.0]).unwrap(), 11.0); // ≤ goes left, both levels
        assert_eq!(m.predict(&[0.5, -0.9]).unwrap(), 12.0);
        assert_eq!(m.predict(&[0.51, 0.0]).unwrap(), 13.0);
        // missing type None: NaN reads as 0 (left at the root, right at x1 ≤ -1), default ignored
        assert_eq!(m.predict(&[f64::NAN, f64::NAN]).unwrap(), 12.0);
        let m = small(MissingType::NaN, false);
        assert_eq!(m.predict(&[f64::NAN, -5.0]).unwrap(), 13.0); // NaN to the default (right)
        assert_eq!(m.predict(&[0.0, -5.0]).unwrap(), 11.0); // 0 is not missing here
        let m = small(MissingType::Zero, false);
        assert_eq!(m.predict(&[0.0, -5.0]).unwrap(), 13.0); // 0 to the default (right)
        assert_eq!(m.predict(&[1e-36, -5.0]).unwrap(), 13.0);
        assert_eq!(m.predict(&[-ZERO_THRESHOLD, -5.0]).unwrap(), 13.0);
        assert_eq!(m.predict(&[1e-34, -5.0]).unwrap(), 11.0); // beyond kZeroThreshold: compared
        assert_eq!(m.predict(&[f64::NAN, -5.0]).unwrap(), 13.0); // NaN → 0 → missing
        let m = small(MissingType::Zero, true);
        assert_eq!(m.predict(&[0.0, -5.0]).unwrap(), 11.0);
    }

    #[test]
    fn average_and_batch() {
        let mut b = Builder::default();
        let (a, c) = (b.leaf(1.0), b.leaf(4.0));
        b.push_root(a);
        b.push_root(c);
        let m = b.finish(1, true).unwrap();
        assert_eq!(m.predict(&[0.0]).unwrap(), 2.5);
        let mut out = Vec::new();
        small(MissingType::None, false).predict_into(&[0.0, -2.0, 1.0, 1.0], &mut out).unwrap();
        assert_eq!(out, [11.0, 13.0]);
        assert!(matches!(small(MissingType::None, false).predict(&[1.0]), Err(Error::Shape(_))));
        assert!(matches!(small(MissingType::None, false).predict_into(&[1.0; 3], &mut out), Err(Error::Shape(_))));
    }

    #[test]
    fn extended_appends_the_trees_of_a_delta() {
        let a = small(MissingType::None, false);
        let b = small(MissingType::Zero, true);
        let ab = a.extended(&b).unwrap();
        assert_eq!(ab.num_trees(), 4);
        for x in [[0.0, -2.0], [0.6, 0.0], [0.0, 5.0]] {
            assert_eq!(ab.predict(&x).unwrap(), a.predict(&x).unwrap() + b.predict(&x).unwrap());
        }
        let mut one = Builder::default();
        let l = one.leaf(1.0);
        one.push_root(l);
        assert!(matches!(a.extended(&one.finish(3, false).unwrap()), Err(Error::Shape(_))));
    }

    #[test]
    fn finish_rejects_dangling_links_cycles_and_bad_features() {
        let mut b = Builder::default();
        let r = node(&mut b, 0.0, 0, false, MissingType::None);
        let l = b.leaf(1.0);
        b.set_children(r, l, LEAF | 7); // leaf 7 does not exist
        b.push_root(r);
        assert!(matches!(b.finish(1, false), Err(Error::Shape(m)) if m.contains("dangling")));
        let mut b = Builder::default();
        let r = node(&mut b, 0.0, 0, false, MissingType::None);
        let l = b.leaf(1.0);
        b.set_children(r, l, r); // a cycle
        assert!(matches!(b.finish(1, false), Err(Error::Shape(m)) if m.contains("dangling")));
        let mut b = Builder::default();
        let r = node(&mut b, 0.0, 3, false, MissingType::None);
        let (l, rr) = (b.leaf(1.0), b.leaf(2.0));
        b.set_children(r, l, rr);
        assert!(matches!(b.finish(2, false), Err(Error::Shape(m)) if m.contains("feature")));
    }

    /// A random ensemble: `trees` trees of up to `leaves` leaves on `features` features, with
    /// thresholds from a small shared set (so trees share them), all missing types.
    fn random(seed: u64, trees: usize, leaves: usize, features: u32, missing: bool) -> TreeEnsemble {
        let mut state = seed;
        let mut next = move || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            state >> 33
        };
        let mut b = Builder::default();
        for _ in 0..trees {
            let root = if next() % 10 == 0 { b.leaf(1.0) } else { u32::MAX };
            if root != u32::MAX {
                b.push_root(root);
                continue;
            }
            // grow by splitting a random leaf position until `leaves` leaves
            let mut open = vec![(u32::MAX, 0usize)]; // (parent node, side) of each open leaf
            let mut made: Vec<u32> = Vec::new();
            let mut count = 1;
            let mut pending: Vec<(u32, usize, u32)> = Vec::new(); // (parent, side, child link)
            while count < leaves && !open.is_empty() {
                let (parent, side) = open.swap_remove((next() as usize) % open.len());
                let missing_type = if missing {
                    [MissingType::None, MissingType::Zero, MissingType::NaN][next() as usize % 3]
                } else {
                    MissingType::None
                };
                let threshold = [-1.5, -0.25, 0.0, 1e-36, 0.5, 0.75, 2.0][next() as usize % 7];
                let n = b.node(threshold, (next() % features as u64) as u32, next() % 2 == 0, missing_type);
                made.push(n);
                pending.push((parent, side, n));
                open.push((n, 0));
                open.push((n, 1));
                count += 1;
            }
            let mut children: std::collections::HashMap<(u32, usize), u32> = Default::default();
            for &(parent, side, n) in &pending {
                children.insert((parent, side), n);
            }
            for &(parent, side) in &open {
                let l = b.leaf((next() % 2001) as f64 / 1000.0 - 1.0);
                children.insert((parent, side), l);
            }
            for &n in &made {
                b.set_children(n, children[&(n, 0)], children[&(n, 1)]);
            }
            b.push_root(children[&(u32::MAX, 0)]);
        }
        b.finish(features as usize, false).unwrap()
    }

    fn random_rows(seed: u64, n: usize, features: usize) -> Vec<f64> {
        let mut state = seed;
        (0..n * features)
            .map(|_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let k = state >> 33;
                match k % 13 {
                    0 => f64::NAN,
                    1 => 0.0,
                    2 => -0.0,
                    3 => 0.5, // a threshold exactly
                    4 => 1e-36,
                    5 => f64::INFINITY,
                    _ => (k % 4001) as f64 / 1000.0 - 2.0,
                }
            })
            .collect()
    }

    #[test]
    fn every_kernel_matches_the_portable_walk_bit_for_bit() {
        for (seed, trees, leaves, features, missing) in [
            (1, 1000, 31, 6, false),
            (2, 97, 31, 6, true),
            (3, 5, 3, 1, true),
            (4, 300, 64, 16, false),
            (5, 0, 1, 2, false),
        ] {
            let default = random(seed, trees, leaves, features, missing);
            assert_eq!(default.isa(), Isa::detect());
            let p = default.clone().portable();
            assert_eq!(p.isa(), Isa::Baseline);
            assert!(!p.uses_avx512());
            let rows = random_rows(seed, 300, features as usize);
            let mut b = Vec::new();
            p.predict_into(&rows, &mut b).unwrap();
            for isa in Isa::ALL.into_iter().filter(|isa| isa.is_available()) {
                let m = default.clone().with_isa(isa).unwrap();
                assert_eq!(m.isa(), isa);
                assert_eq!(m.uses_avx512(), isa == Isa::Avx512);
                let mut a = Vec::new();
                m.predict_into(&rows, &mut a).unwrap();
                for (k, x) in rows.chunks(features as usize).enumerate() {
                    let want = p.predict(x).unwrap();
                    assert_eq!(b[k].to_bits(), want.to_bits(), "portable batch, row {k}");
                    assert_eq!(a[k].to_bits(), want.to_bits(), "{isa:?} batch, seed {seed} row {k}");
                    assert_eq!(m.predict(x).unwrap().to_bits(), want.to_bits(), "{isa:?} single, seed {seed} row {k}");
                }
            }
        }
    }

    /// The portable walk, written out plainly: one tree after another, LightGBM's rules.
    fn reference(m: &TreeEnsemble, x: &[f64]) -> f64 {
        let mut sum = 0.0;
        for &root in &m.roots {
            let mut link = root;
            while link & LEAF == 0 {
                let n = &m.nodes[link as usize];
                let v = x[n.feature as usize];
                let v = if v.is_nan() && n.missing != MissingType::NaN { 0.0 } else { v };
                let missing = match n.missing {
                    MissingType::None => false,
                    MissingType::Zero => v.abs() <= ZERO_THRESHOLD,
                    MissingType::NaN => v.is_nan(),
                };
                link = if (missing && n.default_left) || (!missing && v <= n.threshold) { n.left } else { n.right };
            }
            sum += m.leaves[(link & !LEAF) as usize];
        }
        sum
    }

    #[test]
    fn kernels_agree_with_a_plain_walk_on_time_ordered_and_many_rows() {
        // smooth rows (blocks whose samples stay together, as at 1 kHz) and more rows than a
        // block, with a tail; 9 and 16 features (the AVX2 rank lookup's two-permute path)
        for (seed, features) in [(7u64, 6u32), (8, 9), (9, 16)] {
            let m = random(seed, 200, 31, features, false);
            let f = features as usize;
            let rows: Vec<f64> = (0..1000 * f)
                .map(|i| ((i / f) as f64 * 0.003 + (i % f) as f64).sin() * 2.5 - 0.1 * (i % f) as f64)
                .collect();
            for isa in Isa::ALL.into_iter().filter(|isa| isa.is_available()) {
                let m = m.clone().with_isa(isa).unwrap();
                let mut out = Vec::new();
                m.predict_into(&rows, &mut out).unwrap();
                for (k, x) in rows.chunks(f).enumerate() {
                    let want = reference(&m, x);
                    assert_eq!(out[k].to_bits(), want.to_bits(), "{isa:?} batch, {features} features, row {k}");
                    assert_eq!(m.predict_unchecked(x).to_bits(), want.to_bits(), "{isa:?} single, row {k}");
                }
            }
        }
    }

    #[test]
    fn with_isa_forces_the_kernels_and_extended_keeps_them() {
        let m = random(10, 50, 15, 6, false);
        for isa in Isa::ALL {
            match m.clone().with_isa(isa) {
                Ok(forced) => {
                    assert!(isa.is_available());
                    assert_eq!(forced.isa(), isa);
                    assert_eq!(forced.extended(&m).unwrap().isa(), isa);
                }
                Err(e) => {
                    assert!(!isa.is_available());
                    assert!(matches!(e, Error::Config { field: "isa", .. }), "{e}");
                }
            }
        }
        assert_eq!(m.clone().portable().extended(&m).unwrap().isa(), Isa::Baseline);
    }

    #[test]
    fn models_outside_the_compact_layout_use_the_portable_walk() {
        let m = random(6, 10, 8, 17, false); // 17 features: beyond the 4-bit feature field
        assert_eq!(m.isa(), Isa::Baseline);
        let x = random_rows(6, 1, 17);
        for isa in Isa::ALL.into_iter().filter(|isa| isa.is_available()) {
            let forced = m.clone().with_isa(isa).unwrap();
            assert_eq!(forced.isa(), Isa::Baseline);
            assert_eq!(forced.predict(&x).unwrap().to_bits(), reference(&m, &x).to_bits());
        }
    }
}
