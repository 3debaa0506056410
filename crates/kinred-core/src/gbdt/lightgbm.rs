//! LightGBM's JSON model dump (`Booster.dump_model()`, version `v4`), read directly into a
//! [`TreeEnsemble`]. Every problem is an [`Error::Weights`] naming the file and the JSON path of
//! the field (`tree_info[3].tree_structure.left_child.decision_type`, `max_feature_idx`, …).
//!
//! What is accepted: one tree per iteration (regression: `num_class` = 1), an objective whose
//! output is the raw score (regression, regression_l1, huber, fair, quantile, mape; others
//! apply a link function LightGBM's `predict` would apply too, and are refused rather than
//! silently returned raw), numerical splits (`decision_type` "<="), constant-leaf trees (no
//! `linear_tree`). A tree must be exactly what `num_leaves` says: its splits numbered 0 …
//! num_leaves − 2 and its leaves 0 … num_leaves − 1, each once. Trees deeper than serde_json's
//! nesting limit (about 125 levels) are refused as invalid JSON.

use std::path::Path;

use serde::Deserialize;
use serde_json::Value;

use super::{Builder, MissingType, TreeEnsemble, LEAF};
use crate::weights::{boolean, finite, integer, named, parse, read_text, required, string};
use crate::{Error, Result};

/// The most features a model may split on (a sanity bound: the force predictor has 6).
pub const GBDT_MAX_FEATURES: usize = 4096;

/// Objectives whose prediction is the raw sum of leaves.
const RAW_OBJECTIVES: [&str; 6] = ["regression", "regression_l1", "huber", "fair", "quantile", "mape"];

/// What the dump says about the model beside its trees.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LightGbmInfo {
    /// The dump's `version` (LightGBM 4 writes "v4").
    pub version: String,
    /// The objective as LightGBM wrote it (e.g. "regression").
    pub objective: String,
    pub feature_names: Vec<String>,
}

#[derive(Deserialize)]
struct RawDump {
    name: Option<Value>,
    version: Option<Value>,
    num_class: Option<Value>,
    num_tree_per_iteration: Option<Value>,
    max_feature_idx: Option<Value>,
    objective: Option<Value>,
    average_output: Option<Value>,
    feature_names: Option<Vec<Value>>,
    tree_info: Option<Vec<RawTree>>,
}

#[derive(Deserialize)]
struct RawTree {
    num_leaves: Option<Value>,
    num_cat: Option<Value>,
    tree_structure: Option<RawNode>,
}

#[derive(Deserialize)]
struct RawNode {
    split_index: Option<Value>,
    split_feature: Option<Value>,
    threshold: Option<Value>,
    decision_type: Option<Value>,
    default_left: Option<Value>,
    missing_type: Option<Value>,
    left_child: Option<Box<RawNode>>,
    right_child: Option<Box<RawNode>>,
    leaf_index: Option<Value>,
    leaf_value: Option<Value>,
    leaf_coeff: Option<Value>,
}

impl TreeEnsemble {
    /// Reads a LightGBM JSON model dump; I/O problems are [`Error::Io`].
    pub fn load_lightgbm(path: impl AsRef<Path>) -> Result<(Self, LightGbmInfo)> {
        let (text, shown) = read_text(path.as_ref())?;
        Self::from_lightgbm_json(&text, &shown)
    }

    /// Parses and checks the text of a LightGBM JSON model dump; `path` only names it in errors.
    pub fn from_lightgbm_json(text: &str, path: &str) -> Result<(Self, LightGbmInfo)> {
        parse::<RawDump>(text, path)?.check(path)
    }

    /// A LightGBM JSON model dump of these trees with `info` (what
    /// [`TreeEnsemble::from_lightgbm_json`] reads back to an equal ensemble with the same
    /// predictions, bit for bit): only the fields this loader reads, each tree's splits and
    /// leaves numbered depth-first, left before right (the order the loader stores them in).
    pub fn to_lightgbm_json(&self, info: &LightGbmInfo) -> String {
        let trees: Vec<Value> = self
            .roots
            .iter()
            .enumerate()
            .map(|(t, &root)| {
                let mut counts = (0u64, 0u64);
                let structure = self.dump_subtree(root, &mut counts);
                serde_json::json!({"tree_index": t, "num_leaves": counts.1, "num_cat": 0, "tree_structure": structure})
            })
            .collect();
        let mut doc = serde_json::json!({
            "name": "tree",
            "version": info.version,
            "num_class": 1,
            "num_tree_per_iteration": 1,
            "max_feature_idx": self.num_features - 1,
            "objective": info.objective,
            "average_output": self.average,
            "tree_info": trees,
        });
        if !info.feature_names.is_empty() {
            doc["feature_names"] = info.feature_names.clone().into();
        }
        doc.to_string()
    }

    /// The dump of the subtree at `link`; `counts` numbers the splits and leaves seen so far.
    fn dump_subtree(&self, link: u32, counts: &mut (u64, u64)) -> Value {
        if link & LEAF != 0 {
            counts.1 += 1;
            return serde_json::json!({"leaf_index": counts.1 - 1, "leaf_value": self.leaves[(link & !LEAF) as usize]});
        }
        let n = self.nodes[link as usize];
        counts.0 += 1;
        let index = counts.0 - 1;
        let left = self.dump_subtree(n.left, counts);
        let right = self.dump_subtree(n.right, counts);
        serde_json::json!({
            "split_index": index,
            "split_feature": n.feature,
            "threshold": n.threshold,
            "decision_type": "<=",
            "default_left": n.default_left,
            "missing_type": n.missing.name(),
            "left_child": left,
            "right_child": right,
        })
    }
}

/// A count or an index.
fn uint(path: &str, field: &str, v: &Option<Value>) -> Result<u64> {
    integer(path, field, v.as_ref(), 0, u64::MAX)
}

impl RawDump {
    fn check(self, path: &str) -> Result<(TreeEnsemble, LightGbmInfo)> {
        if let Some(name) = &self.name {
            if name.as_str() != Some("tree") {
                return Err(Error::weights(path, "name", format!("expected \"tree\" (a LightGBM dump), got {name}")));
            }
        }
        let version = string(path, "version", self.version.as_ref())?.to_string();
        if version != "v4" {
            return Err(Error::weights(path, "version", format!("expected \"v4\" (LightGBM 4), got {version:?}")));
        }
        let classes = uint(path, "num_class", &self.num_class)?;
        let per_iter = uint(path, "num_tree_per_iteration", &self.num_tree_per_iteration)?;
        if classes != 1 || per_iter != 1 {
            return Err(Error::weights(
                path,
                "num_tree_per_iteration",
                format!(
                    "one tree per iteration expected (regression), got num_class {classes}, {per_iter} per iteration"
                ),
            ));
        }
        let objective = string(path, "objective", self.objective.as_ref())?.to_string();
        let head = objective.split_whitespace().next().unwrap_or("");
        if !RAW_OBJECTIVES.contains(&head) {
            return Err(Error::weights(
                path,
                "objective",
                format!(
                    "{objective:?} applies an output transform; regression objectives only ({})",
                    RAW_OBJECTIVES.join(", ")
                ),
            ));
        }
        let max_idx = integer(path, "max_feature_idx", self.max_feature_idx.as_ref(), 0, GBDT_MAX_FEATURES as u64 - 1)?;
        let num_features = max_idx as usize + 1;
        let average = match &self.average_output {
            None => false,
            v => boolean(path, "average_output", v.as_ref())?,
        };
        let mut feature_names = Vec::new();
        if let Some(names) = &self.feature_names {
            if names.len() != num_features {
                return Err(Error::weights(
                    path,
                    "feature_names",
                    format!("{} names for max_feature_idx + 1 = {num_features} features", names.len()),
                ));
            }
            for (i, n) in names.iter().enumerate() {
                feature_names.push(string(path, &format!("feature_names[{i}]"), Some(n))?.to_string());
            }
        }
        let trees = required(path, "tree_info", self.tree_info.as_ref())?;
        if trees.is_empty() {
            return Err(Error::weights(path, "tree_info", "no trees"));
        }
        let mut b = Builder::default();
        for (t, tree) in trees.iter().enumerate() {
            let at = format!("tree_info[{t}]");
            let leaves = uint(path, &format!("{at}.num_leaves"), &tree.num_leaves)? as usize;
            if leaves == 0 {
                return Err(Error::weights(path, format!("{at}.num_leaves"), "must be at least 1"));
            }
            if let Some(c) = &tree.num_cat {
                if c.as_u64() != Some(0) {
                    return Err(Error::weights(
                        path,
                        format!("{at}.num_cat"),
                        format!("categorical splits are not supported, got {c}"),
                    ));
                }
            }
            let root = required(path, &format!("{at}.tree_structure"), tree.tree_structure.as_ref())?;
            let mut seen = Seen { splits: vec![false; leaves.saturating_sub(1)], leaves: vec![false; leaves] };
            let (nodes0, leaves0) = b.counts();
            let link =
                build(&mut b, root, path, &format!("{at}.tree_structure"), num_features, &mut seen, leaves == 1)?;
            let (nodes1, leaves1) = b.counts();
            if leaves1 - leaves0 != leaves || nodes1 - nodes0 != leaves - 1 {
                return Err(Error::weights(
                    path,
                    format!("{at}.tree_structure"),
                    format!("{} leaves and {} splits, num_leaves says {leaves}", leaves1 - leaves0, nodes1 - nodes0),
                ));
            }
            b.push_root(link);
        }
        let ensemble = b.finish(num_features, average).map_err(|e| Error::weights(path, "tree_info", e.to_string()))?;
        Ok((ensemble, LightGbmInfo { version, objective, feature_names }))
    }
}

/// Which split and leaf numbers a tree has used.
struct Seen {
    splits: Vec<bool>,
    leaves: Vec<bool>,
}

fn mark(path: &str, field: &str, v: &Option<Value>, used: &mut [bool], what: &str) -> Result<()> {
    let i = uint(path, field, v)? as usize;
    match used.get_mut(i) {
        Some(u) if !*u => {
            *u = true;
            Ok(())
        }
        Some(_) => Err(Error::weights(path, field, format!("{what} {i} appears twice"))),
        None => Err(Error::weights(path, field, format!("{what} {i} is out of range 0..{}", used.len()))),
    }
}

/// Adds the subtree at `n` depth-first (a split, then its left subtree, then its right) and
/// returns its link. `single`: a one-leaf tree, whose leaf LightGBM writes without an index.
fn build(
    b: &mut Builder,
    n: &RawNode,
    path: &str,
    at: &str,
    features: usize,
    seen: &mut Seen,
    single: bool,
) -> Result<u32> {
    let is_split = n.left_child.is_some() || n.right_child.is_some() || n.split_feature.is_some();
    if !is_split {
        if n.leaf_value.is_none() {
            return Err(Error::weights(
                path,
                at,
                "a dangling child: neither a split (split_feature, left_child, right_child) nor a leaf (leaf_value)",
            ));
        }
        if n.leaf_coeff.is_some() {
            return Err(Error::weights(path, format!("{at}.leaf_coeff"), "linear trees are not supported"));
        }
        if single && n.leaf_index.is_none() {
            seen.leaves[0] = true;
        } else {
            mark(path, &format!("{at}.leaf_index"), &n.leaf_index, &mut seen.leaves, "leaf_index")?;
        }
        return Ok(b.leaf(finite(path, &format!("{at}.leaf_value"), n.leaf_value.as_ref())?));
    }
    mark(path, &format!("{at}.split_index"), &n.split_index, &mut seen.splits, "split_index")?;
    let decision = string(path, &format!("{at}.decision_type"), n.decision_type.as_ref())?;
    if decision != "<=" {
        return Err(Error::weights(
            path,
            format!("{at}.decision_type"),
            format!("unknown decision type {decision:?} (numerical \"<=\" only; \"==\" is a categorical split)"),
        ));
    }
    let feature = uint(path, &format!("{at}.split_feature"), &n.split_feature)? as usize;
    if feature >= features {
        return Err(Error::weights(
            path,
            format!("{at}.split_feature"),
            format!("feature {feature}, but the model has {features} (max_feature_idx + 1)"),
        ));
    }
    let threshold = finite(path, &format!("{at}.threshold"), n.threshold.as_ref())?;
    let default_left = boolean(path, &format!("{at}.default_left"), n.default_left.as_ref())?;
    let missing: MissingType = named(path, &format!("{at}.missing_type"), n.missing_type.as_ref())?;
    let (Some(left), Some(right)) = (&n.left_child, &n.right_child) else {
        let which = if n.left_child.is_none() { "left_child" } else { "right_child" };
        return Err(Error::weights(path, format!("{at}.{which}"), "missing: a split needs two children"));
    };
    let node = b.node(threshold, feature as u32, default_left, missing);
    let l = build(b, left, path, &format!("{at}.left_child"), features, seen, false)?;
    let r = build(b, right, path, &format!("{at}.right_child"), features, seen, false)?;
    b.set_children(node, l, r);
    Ok(node)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn split(index: u64, feature: u64, threshold: f64, left: Value, right: Value) -> Value {
        json!({"split_index": index, "split_feature": feature, "split_gain": 1.0, "threshold": threshold,
               "decision_type": "<=", "default_left": true, "missing_type": "None",
               "internal_value": 0.0, "internal_weight": 1, "internal_count": 1,
               "left_child": left, "right_child": right})
    }

    fn leaf(index: u64, value: f64) -> Value {
        json!({"leaf_index": index, "leaf_value": value, "leaf_weight": 1, "leaf_count": 1})
    }

    /// Two trees: x1 ≤ 0.25 ? (x0 ≤ -1 ? 0.5 : 1.5) : -2, and a one-leaf tree of 0.125.
    fn dump() -> Value {
        json!({"name": "tree", "version": "v4", "num_class": 1, "num_tree_per_iteration": 1, "label_index": 0,
               "max_feature_idx": 2, "objective": "regression", "average_output": false,
               "feature_names": ["a", "b", "c"], "monotone_constraints": [], "feature_infos": {},
               "tree_info": [
                   {"tree_index": 0, "num_leaves": 3, "num_cat": 0, "shrinkage": 1,
                    "tree_structure": split(0, 1, 0.25, split(1, 0, -1.0, leaf(0, 0.5), leaf(2, 1.5)), leaf(1, -2.0))},
                   {"tree_index": 1, "num_leaves": 1, "num_cat": 0, "shrinkage": 0.1,
                    "tree_structure": {"leaf_value": 0.125}}],
               "feature_importances": {}, "pandas_categorical": null})
    }

    fn load(v: &Value) -> Result<(TreeEnsemble, LightGbmInfo)> {
        TreeEnsemble::from_lightgbm_json(&v.to_string(), "m.json")
    }

    #[track_caller]
    fn assert_field(v: &Value, want: &str, reason_has: &str) {
        match load(v) {
            Err(Error::Weights { path, field, reason }) => {
                assert_eq!(path, "m.json");
                assert_eq!(field, want, "reason: {reason}");
                assert!(reason.contains(reason_has), "{field}: {reason:?} lacks {reason_has:?}");
            }
            Err(e) => panic!("expected a Weights error on {want}, got {e:?}"),
            Ok(_) => panic!("expected a Weights error on {want}, got a model"),
        }
    }

    #[test]
    fn reads_a_dump_and_predicts() {
        let (m, info) = load(&dump()).unwrap();
        assert_eq!((m.num_features(), m.num_trees(), m.num_nodes(), m.num_leaves()), (3, 2, 2, 4));
        assert_eq!(info.feature_names, ["a", "b", "c"]);
        assert_eq!(info.objective, "regression");
        assert_eq!(m.predict(&[-1.0, 0.25, 9.0]).unwrap(), 0.5 + 0.125);
        assert_eq!(m.predict(&[0.0, 0.0, 9.0]).unwrap(), 1.5 + 0.125);
        assert_eq!(m.predict(&[0.0, 0.3, 9.0]).unwrap(), -2.0 + 0.125);
    }

    #[test]
    fn bad_dumps_name_the_field() {
        let text = dump().to_string();
        // truncated
        let cut = TreeEnsemble::from_lightgbm_json(&text[..text.len() / 2], "m.json");
        assert!(matches!(cut, Err(Error::Weights { ref reason, .. }) if reason.contains("truncated")), "{cut:?}");
        let mut v = dump();
        v["version"] = json!("v3");
        assert_field(&v, "version", "v4");
        let mut v = dump();
        v["objective"] = json!("binary sigmoid:1");
        assert_field(&v, "objective", "output transform");
        let mut v = dump();
        v["num_class"] = json!(3);
        assert_field(&v, "num_tree_per_iteration", "num_class 3");
        let mut v = dump();
        v["feature_names"] = json!(["a", "b"]);
        assert_field(&v, "feature_names", "2 names");
        let mut v = dump();
        v.as_object_mut().unwrap().remove("tree_info");
        assert_field(&v, "tree_info", "missing");
        // a feature the model does not have (feature count mismatch)
        let mut v = dump();
        v["tree_info"][0]["tree_structure"]["split_feature"] = json!(3);
        assert_field(&v, "tree_info[0].tree_structure.split_feature", "has 3");
        // an unknown decision type
        let mut v = dump();
        v["tree_info"][0]["tree_structure"]["left_child"]["decision_type"] = json!("==");
        assert_field(&v, "tree_info[0].tree_structure.left_child.decision_type", "unknown decision type");
        let mut v = dump();
        v["tree_info"][0]["tree_structure"]["missing_type"] = json!("Sometimes");
        assert_field(&v, "tree_info[0].tree_structure.missing_type", "unknown missing_type \"Sometimes\"");
        // dangling children: an empty child, a missing child, a leaf index out of range or reused
        let mut v = dump();
        v["tree_info"][0]["tree_structure"]["right_child"] = json!({});
        assert_field(&v, "tree_info[0].tree_structure.right_child", "dangling");
        let mut v = dump();
        v["tree_info"][0]["tree_structure"].as_object_mut().unwrap().remove("right_child");
        assert_field(&v, "tree_info[0].tree_structure.right_child", "two children");
        let mut v = dump();
        v["tree_info"][0]["tree_structure"]["right_child"]["leaf_index"] = json!(7);
        assert_field(&v, "tree_info[0].tree_structure.right_child.leaf_index", "out of range");
        let mut v = dump();
        v["tree_info"][0]["tree_structure"]["right_child"]["leaf_index"] = json!(0);
        assert_field(&v, "tree_info[0].tree_structure.right_child.leaf_index", "twice");
        let mut v = dump();
        v["tree_info"][0]["num_leaves"] = json!(4);
        assert_field(&v, "tree_info[0].tree_structure", "num_leaves says 4");
        let mut v = dump();
        v["tree_info"][0]["tree_structure"]["threshold"] = json!("0.5");
        assert_field(&v, "tree_info[0].tree_structure.threshold", "finite number");
        let mut v = dump();
        v["tree_info"][1]["tree_structure"]["leaf_coeff"] = json!([1.0]);
        assert_field(&v, "tree_info[1].tree_structure.leaf_coeff", "linear");
        let mut v = dump();
        v["tree_info"][1]["num_cat"] = json!(2);
        assert_field(&v, "tree_info[1].num_cat", "categorical");
    }

    #[test]
    fn writes_a_dump_back() {
        let (m, info) = load(&dump()).unwrap();
        let (back, info2) = TreeEnsemble::from_lightgbm_json(&m.to_lightgbm_json(&info), "m.json").unwrap();
        assert_eq!((&back, &info2), (&m, &info));
        // two models joined by `extended`, without feature names
        let both = m.extended(&m).unwrap();
        let bare = LightGbmInfo { feature_names: vec![], ..info };
        let (back, info3) = TreeEnsemble::from_lightgbm_json(&both.to_lightgbm_json(&bare), "m.json").unwrap();
        assert_eq!((&back, &info3), (&both, &bare));
        let (m, info) = TreeEnsemble::load_lightgbm(crate::shipped_model("gbdt_force.x.json")).unwrap();
        let (back, info2) = TreeEnsemble::from_lightgbm_json(&m.to_lightgbm_json(&info), "x.json").unwrap();
        assert_eq!((&back, &info2), (&m, &info));
        let xs: Vec<f64> = (0..6 * 300).map(|i| (i as f64 * 0.71).sin() * 0.05).collect();
        let (mut pa, mut pb) = (Vec::new(), Vec::new());
        m.predict_into(&xs, &mut pa).unwrap();
        back.predict_into(&xs, &mut pb).unwrap();
        assert_eq!(
            pa.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            pb.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }
}
