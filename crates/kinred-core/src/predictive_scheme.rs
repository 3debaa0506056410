//! The predictive scheme of §2.6.2, eq. 2.64–2.66: both sides of the teleoperation hold the same
//! force predictor, the operator (OP) feels the prediction instead of waiting for the force,
//! and the teleoperator (TOP), which measures the true force, triggers an update when the
//! prediction it can check is noticeably wrong (Weber's law).
//!
//! Per tick i, with the true force F_i measured at the TOP:
//!
//! - **OP** (eq. 2.64): F′_i = Λ(x_i, ẋ_i), from its own position and velocity;
//! - **TOP** (eq. 2.65): F″_i = Λ(x̃_i, x̃̇_i), from the command it reconstructed (what crossed
//!   the forward channel, e.g. PD with eq. 2.7 recovery);
//! - **update control** (eq. 2.66): an update happens iff ‖F_i − F″_i‖ > α_f ‖F_i‖ (strict; with
//!   F_i = 0 that is any error), or, with an absolute `floor` (0 in the thesis), iff
//!   ‖F_i − F″_i‖ > max(α_f ‖F_i‖, floor): a force resting at exactly 0 (free air) then tolerates
//!   prediction errors up to the floor, as PD's `floor` does. This is the thesis's accounting: the update is counted, and the
//!   true sample crosses the backward channel and is what the OP feels at that tick. Otherwise
//!   the OP feels F′_i.
//!
//! The same rule drives the two classic predictors for comparison, where the "model" is the
//! force samples sent so far and both sides predict alike (F′ = F″): **ZOH** holds the last sent
//! sample (eq. 2.4) and **FOLP** extrapolates the last two (eq. 2.6); before anything was sent
//! they predict nothing, so the first tick is always an update.
//!
//! What the OP feels is scored by the predictive rate (eq. 5.15–5.16,
//! [`crate::metrics::predictive_rate`]) and HPW-PSNR against the true force.

use crate::gbdt::TreeEnsemble;
use crate::{Error, Result};

/// Features of the force predictor: position (3) then velocity (3).
pub const FEATURES: usize = 6;
/// Force axes.
pub const AXES: usize = 3;

/// Which force predictor both sides run.
#[derive(Debug, Clone, Copy)]
pub enum ForcePredictor<'a> {
    /// One tree ensemble per force axis, each on the 6 features (position, velocity).
    Gbdt([&'a TreeEnsemble; AXES]),
    /// Hold the last sent force sample.
    Zoh,
    /// Extrapolate the last two sent force samples linearly (in ticks).
    Folp,
}

impl ForcePredictor<'_> {
    pub fn name(&self) -> &'static str {
        match self {
            ForcePredictor::Gbdt(_) => "gbdt",
            ForcePredictor::Zoh => "zoh",
            ForcePredictor::Folp => "folp",
        }
    }
}

/// What a run produced, per tick.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictiveRun {
    /// Eq. 2.66: the tick triggered an update (the true sample was sent back).
    pub updates: Vec<bool>,
    /// What the OP feels, N × 3: the true force at an update, the OP's prediction F′ otherwise.
    pub felt: Vec<f64>,
    /// The TOP's prediction F″, N × 3 (for ZOH and FOLP the same as the OP's).
    pub top_prediction: Vec<f64>,
    /// The OP's prediction F′, N × 3, before an update replaces it (what the predictor alone
    /// would have given the operator; zeros where ZOH / FOLP had nothing yet).
    pub op_prediction: Vec<f64>,
}

impl PredictiveRun {
    pub fn num_updates(&self) -> usize {
        self.updates.iter().filter(|u| **u).count()
    }
}

fn sq_norm(a: &[f64]) -> f64 {
    a.iter().map(|v| v * v).sum()
}

/// Eq. 2.66: ‖f − p‖ > max(α‖f‖, floor) (squared, so no square root; α, floor ≥ 0).
#[inline]
pub fn noticeable(f: &[f64], p: &[f64], alpha: f64, floor: f64) -> bool {
    let err: f64 = f.iter().zip(p).map(|(a, b)| (a - b) * (a - b)).sum();
    err > (alpha * alpha * sq_norm(f)).max(floor * floor)
}

/// Runs the scheme over N ticks. `op_features` and `top_features` are N × 6 row-major (the
/// OP's true position and velocity, the TOP's reconstructed command), `force` N × 3 the true
/// force at the TOP. The classic predictors ignore the features (pass the same arrays).
pub fn run_predictive(
    predictor: ForcePredictor<'_>,
    alpha_f: f64,
    floor: f64,
    op_features: &[f64],
    top_features: &[f64],
    force: &[f64],
) -> Result<PredictiveRun> {
    if !(alpha_f.is_finite() && alpha_f >= 0.0) {
        return Err(Error::config("alpha_f", format!("must be a finite number >= 0, got {alpha_f}")));
    }
    if !(floor.is_finite() && floor >= 0.0) {
        return Err(Error::config("floor", format!("must be a finite number >= 0, got {floor}")));
    }
    if !force.len().is_multiple_of(AXES) {
        return Err(Error::Shape(format!("force: {} values are not whole 3-axis samples", force.len())));
    }
    let n = force.len() / AXES;
    for (what, x) in [("op_features", op_features), ("top_features", top_features)] {
        if x.len() != n * FEATURES {
            return Err(Error::Shape(format!("{what}: {} values, expected {n} × {FEATURES}", x.len())));
        }
    }
    if let Some(i) = force.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite { what: "force", index: i / AXES });
    }
    if let ForcePredictor::Gbdt(models) = predictor {
        if let Some(m) = models.iter().find(|m| m.num_features() != FEATURES) {
            return Err(Error::Shape(format!(
                "the force models take {FEATURES} features (position, velocity), one takes {}",
                m.num_features()
            )));
        }
    }
    let mut run = PredictiveRun {
        updates: Vec::with_capacity(n),
        felt: Vec::with_capacity(n * AXES),
        top_prediction: Vec::with_capacity(n * AXES),
        op_prediction: Vec::with_capacity(n * AXES),
    };
    // ZOH / FOLP: the sent samples (tick, force), the last two
    let mut last: Option<(usize, [f64; AXES])> = None;
    let mut before: Option<(usize, [f64; AXES])> = None;
    for i in 0..n {
        let f = &force[i * AXES..(i + 1) * AXES];
        let (op, top): ([f64; AXES], Option<[f64; AXES]>) = match predictor {
            ForcePredictor::Gbdt(models) => {
                let xo = &op_features[i * FEATURES..(i + 1) * FEATURES];
                let xt = &top_features[i * FEATURES..(i + 1) * FEATURES];
                let op = std::array::from_fn(|a| models[a].predict_unchecked(xo));
                let top = std::array::from_fn(|a| models[a].predict_unchecked(xt));
                (op, Some(top))
            }
            ForcePredictor::Zoh => match last {
                Some((_, v)) => (v, Some(v)),
                None => ([0.0; AXES], None),
            },
            ForcePredictor::Folp => match (before, last) {
                (Some((ta, a)), Some((tb, b))) => {
                    let s = (i - tb) as f64 / (tb - ta) as f64;
                    let p = std::array::from_fn(|k| b[k] + (b[k] - a[k]) * s);
                    (p, Some(p))
                }
                (None, Some((_, b))) => (b, Some(b)),
                _ => ([0.0; AXES], None),
            },
        };
        let update = match &top {
            Some(p) => noticeable(f, p, alpha_f, floor),
            None => true,
        };
        run.updates.push(update);
        run.top_prediction.extend_from_slice(&top.unwrap_or([0.0; AXES]));
        run.op_prediction.extend_from_slice(&op);
        if update {
            run.felt.extend_from_slice(f);
            before = last;
            last = Some((i, [f[0], f[1], f[2]]));
        } else {
            run.felt.extend_from_slice(&op);
        }
    }
    Ok(run)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cols(force: &[[f64; 3]]) -> Vec<f64> {
        force.iter().flatten().copied().collect()
    }

    #[test]
    fn zoh_updates_when_the_held_sample_is_noticeably_off() {
        let f = cols(&[[1.0, 0.0, 0.0], [1.05, 0.0, 0.0], [1.2, 0.0, 0.0], [1.25, 0.0, 0.0], [0.0, 0.0, 0.0]]);
        let x = vec![0.0; 5 * FEATURES];
        let r = run_predictive(ForcePredictor::Zoh, 0.1, 0.0, &x, &x, &f).unwrap();
        // tick 0: nothing to hold; 1: |0.05| ≤ 0.105; 2: 0.2 > 0.12; 3: 0.05 ≤ 0.125; 4: 1.2 > 0
        assert_eq!(r.updates, [true, false, true, false, true]);
        assert_eq!(
            r.felt,
            cols(&[[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.2, 0.0, 0.0], [1.2, 0.0, 0.0], [0.0, 0.0, 0.0]])
        );
        assert_eq!(r.num_updates(), 3);
    }

    #[test]
    fn folp_extrapolates_the_last_two_updates() {
        // a ramp 1, 2, 3, …: after two updates FOLP predicts it exactly
        let f: Vec<f64> = (0..6).flat_map(|i| [1.0 + i as f64, 0.0, 0.0]).collect();
        let x = vec![0.0; 6 * FEATURES];
        let r = run_predictive(ForcePredictor::Folp, 0.1, 0.0, &x, &x, &f).unwrap();
        // tick 0 update; tick 1 holds 1 against 2 → update; then 3, 4, 5, 6 predicted exactly
        assert_eq!(r.updates, [true, true, false, false, false, false]);
        assert_eq!(r.felt, f);
    }

    #[test]
    fn zero_force_is_matched_only_exactly_and_bad_input_is_refused() {
        let f = vec![0.0; 6];
        let x = vec![0.0; 2 * FEATURES];
        assert_eq!(run_predictive(ForcePredictor::Zoh, 0.1, 0.0, &x, &x, &f).unwrap().updates, [true, false]);
        assert!(matches!(run_predictive(ForcePredictor::Zoh, -0.1, 0.0, &x, &x, &f), Err(Error::Config { .. })));
        assert!(matches!(run_predictive(ForcePredictor::Zoh, 0.1, f64::NAN, &x, &x, &f), Err(Error::Config { .. })));
        // with a floor, a zero force tolerates a small error
        let g = [0.0, 0.0, 0.0, 0.01, 0.0, 0.0];
        let r = run_predictive(ForcePredictor::Zoh, 0.1, 0.02, &x, &x, &g).unwrap();
        assert_eq!(r.updates, [true, false]);
        assert_eq!(r.op_prediction, [0.0; 6]);
        assert!(matches!(run_predictive(ForcePredictor::Zoh, 0.1, 0.0, &x[..6], &x, &f), Err(Error::Shape(_))));
        let bad = [0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0];
        assert!(matches!(
            run_predictive(ForcePredictor::Zoh, 0.1, 0.0, &x, &x, &bad),
            Err(Error::NonFinite { index: 0, .. })
        ));
    }
}
