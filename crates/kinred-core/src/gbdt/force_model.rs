//! The GBDT force predictor on disk (§2.6, docs/gbdt.md): a manifest (`kind =
//! "kinred.gbdt.force"`, `format_version = 1`, docs/weights.md) naming three LightGBM dumps
//! beside it, one regressor per force axis, each on the features (position, velocity) of
//! eq. 2.64.

use std::path::{Path, PathBuf};

use serde_json::{Map, Value};

use super::{LightGbmInfo, TreeEnsemble};
use crate::weights::{describe, parse_document, read_text, required, string};
use crate::{Error, Result};

/// `kind` of a force-model manifest.
pub const FORCE_MODEL_KIND: &str = "kinred.gbdt.force";
/// The one `format_version` the loader reads.
pub const FORCE_MODEL_FORMAT_VERSION: u64 = 1;
/// The features every axis's regressor takes, in this order (the manifest's `features`).
pub const FORCE_FEATURES: [&str; 6] =
    ["position_x", "position_y", "position_z", "velocity_x", "velocity_y", "velocity_z"];
/// The force axes: the keys of the manifest's `axes`, the order of [`ForceModel::models`].
pub const FORCE_AXES: [&str; 3] = ["x", "y", "z"];

/// A force model: the regressors of F_x, F_y and F_z and the manifest they came from.
#[derive(Debug, Clone)]
pub struct ForceModel {
    /// One ensemble per axis, in the order of [`FORCE_AXES`].
    pub models: [TreeEnsemble; 3],
    /// What each dump says about its model (objective, feature names).
    pub infos: [LightGbmInfo; 3],
    /// The manifest's `trainer` object (the training settings and the data's fingerprint);
    /// empty when there is none.
    pub trainer: Map<String, Value>,
    /// The manifest's path.
    pub path: PathBuf,
}

impl ForceModel {
    /// Reads a manifest and the three dumps it names (file names relative to the manifest's
    /// folder). A malformed manifest is an [`Error::Weights`] naming its field (`kind`,
    /// `format_version`, `features`, `axes.z`, …), a dump that does not load is the dump's own
    /// error, a dump with another feature count an error on `axes.<axis>`; a missing file is
    /// [`Error::Io`].
    pub fn load(path: impl AsRef<Path>) -> Result<ForceModel> {
        let path = path.as_ref();
        let (text, shown) = read_text(path)?;
        let (doc, _): (Value, _) = parse_document(&text, &shown, FORCE_MODEL_KIND, &[FORCE_MODEL_FORMAT_VERSION])?;
        let features = required(&shown, "features", doc.get("features"))?;
        if *features != Value::from(FORCE_FEATURES.to_vec()) {
            return Err(Error::weights(
                &shown,
                "features",
                format!("expected {FORCE_FEATURES:?}, got {}", describe(features)),
            ));
        }
        let axes = required(&shown, "axes", doc.get("axes"))?;
        let axes = axes.as_object().ok_or_else(|| {
            Error::weights(&shown, "axes", format!("expected file names for x, y and z, got {}", describe(axes)))
        })?;
        if let Some(other) = axes.keys().find(|k| !FORCE_AXES.contains(&k.as_str())) {
            return Err(Error::weights(&shown, format!("axes.{other}"), "not a force axis (expected x, y and z)"));
        }
        let file = |axis: &str| string(&shown, &format!("axes.{axis}"), axes.get(axis));
        let files = [file("x")?, file("y")?, file("z")?];
        let dir = path.parent().unwrap_or(Path::new(""));
        let [x, y, z] = [0, 1, 2].map(|i| {
            let (model, info) = TreeEnsemble::load_lightgbm(dir.join(files[i]))?;
            if model.num_features() != FORCE_FEATURES.len() {
                return Err(Error::weights(
                    &shown,
                    format!("axes.{}", FORCE_AXES[i]),
                    format!("the dump takes {} features, a force model {}", model.num_features(), FORCE_FEATURES.len()),
                ));
            }
            Ok((model, info))
        });
        let (x, y, z) = (x?, y?, z?);
        let trainer = doc.get("trainer").and_then(Value::as_object).cloned().unwrap_or_default();
        Ok(ForceModel { models: [x.0, y.0, z.0], infos: [x.1, y.1, z.1], trainer, path: path.to_path_buf() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::weights::DOCUMENT;
    use serde_json::json;

    /// A LightGBM dump of `features` features and one tree, the constant `value`.
    fn dump(features: u64, value: f64) -> Value {
        json!({"name": "tree", "version": "v4", "num_class": 1, "num_tree_per_iteration": 1,
               "max_feature_idx": features - 1, "objective": "regression",
               "tree_info": [{"num_leaves": 1, "num_cat": 0, "tree_structure": {"leaf_value": value}}]})
    }

    fn manifest() -> Value {
        json!({"kind": "kinred.gbdt.force", "format_version": 1, "features": FORCE_FEATURES,
               "axes": {"x": "m.x.json", "y": "m.y.json", "z": "m.z.json"}, "golden": "m.golden.json",
               "trainer": {"rounds": 1, "seed": 0}})
    }

    /// A folder holding the manifest `doc` as `m.json` and the dumps of 6 features it names
    /// (F_x = 1, F_y = 2, F_z = 3), removed when dropped.
    struct Files(PathBuf);

    impl Files {
        fn new(case: &str, doc: &Value) -> Files {
            let dir = std::env::temp_dir().join(format!("kinred-force-model-{}-{case}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            for (axis, v) in FORCE_AXES.iter().zip([1.0, 2.0, 3.0]) {
                std::fs::write(dir.join(format!("m.{axis}.json")), dump(6, v).to_string()).unwrap();
            }
            std::fs::write(dir.join("m.json"), doc.to_string()).unwrap();
            Files(dir)
        }
        fn manifest(&self) -> PathBuf {
            self.0.join("m.json")
        }
        fn load(&self) -> Result<ForceModel> {
            ForceModel::load(self.manifest())
        }
    }

    impl Drop for Files {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    #[track_caller]
    fn assert_field(r: Result<ForceModel>, file: &Path, want: &str, reason_has: &str) {
        match r {
            Err(Error::Weights { path, field, reason }) => {
                assert_eq!((path.as_str(), field.as_str()), (file.to_str().unwrap(), want), "{reason}");
                assert!(reason.contains(reason_has), "{field}: {reason:?} lacks {reason_has:?}");
            }
            other => panic!("expected a Weights error on {want}, got {other:?}"),
        }
    }

    /// The manifest changed by `change`: loading it fails on `field` with `reason_has`.
    #[track_caller]
    fn refused(case: &str, change: impl FnOnce(&mut Value), field: &str, reason_has: &str) {
        let mut doc = manifest();
        change(&mut doc);
        let files = Files::new(case, &doc);
        assert_field(files.load(), &files.manifest(), field, reason_has);
    }

    #[test]
    fn loads_the_three_dumps_beside_the_manifest() {
        let files = Files::new("ok", &manifest());
        let m = files.load().unwrap();
        let x = [0.1; 6];
        let got: Vec<f64> = m.models.iter().map(|e| e.predict(&x).unwrap()).collect();
        assert_eq!(got, [1.0, 2.0, 3.0]);
        assert_eq!(m.infos[2].objective, "regression");
        assert_eq!(m.trainer["rounds"], 1);
        assert_eq!(m.path, files.manifest());
    }

    #[test]
    fn the_shipped_model_loads() {
        let m = ForceModel::load(crate::shipped_model("gbdt_force.json")).unwrap();
        assert!(m.models.iter().all(|e| e.num_features() == 6 && e.num_trees() > 0));
        assert_eq!(m.infos[0].feature_names, FORCE_FEATURES);
    }

    #[test]
    fn a_malformed_manifest_names_the_field() {
        refused("no-kind", |d| drop(d.as_object_mut().unwrap().remove("kind")), "kind", "missing");
        refused(
            "kind",
            |d| d["kind"] = json!("kinred.lstm"),
            "kind",
            "expected \"kinred.gbdt.force\", got \"kinred.lstm\"",
        );
        refused(
            "version",
            |d| d["format_version"] = json!(2),
            "format_version",
            "unsupported version 2 (this build reads 1)",
        );
        refused("features", |d| d["features"] = json!(FORCE_FEATURES[..5]), "features", "expected [\"position_x\"");
        refused(
            "order",
            |d| d["features"] = json!(FORCE_FEATURES.map(|_| "velocity_x")),
            "features",
            "got [\"velocity_x\"",
        );
        refused("no-z", |d| drop(d["axes"].as_object_mut().unwrap().remove("z")), "axes.z", "missing");
        refused("extra", |d| d["axes"]["w"] = json!("m.x.json"), "axes.w", "not a force axis");
        refused("axes", |d| d["axes"] = json!(["m.x.json"]), "axes", "expected file names for x, y and z");
        refused("axis-type", |d| d["axes"]["y"] = json!(3), "axes.y", "expected a string, got 3");
    }

    #[test]
    fn truncated_json_and_bad_dumps_are_refused() {
        let files = Files::new("truncated", &manifest());
        let text = manifest().to_string();
        std::fs::write(files.manifest(), &text[..text.len() / 2]).unwrap();
        assert_field(files.load(), &files.manifest(), DOCUMENT, "truncated JSON");
        // a dump that does not load: its own error, naming the dump
        let files = Files::new("bad-dump", &manifest());
        let y = files.0.join("m.y.json");
        let text = dump(6, 2.0).to_string();
        std::fs::write(&y, &text[..text.len() / 2]).unwrap();
        assert_field(files.load(), &y, DOCUMENT, "truncated JSON");
        std::fs::write(&y, dump(7, 2.0).to_string()).unwrap();
        assert_field(files.load(), &files.manifest(), "axes.y", "the dump takes 7 features, a force model 6");
        std::fs::remove_file(&y).unwrap();
        assert!(matches!(files.load(), Err(Error::Io { source, .. }) if source.kind() == std::io::ErrorKind::NotFound));
    }
}
