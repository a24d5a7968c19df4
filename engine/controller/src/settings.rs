//! A servo run's settings, validated, and where its poses come from.

use super::{ControllerError, MAX_STEPS};
use serde::{Deserialize, Serialize};
use vgrasp_core::resolve::ResolveMode;
use vgrasp_core::servo::{JacobianMode, Stacking};

/// Where the controller's marker depths (the current `x_j, y_j, z_j` and
/// `cam_T_grip0`) come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PoseSource {
    /// Estimated from the markers' image points every cycle
    /// ([`vgrasp_core::pose::PoseEstimator`], warm-started): what a real
    /// controller can do. The default.
    #[default]
    Estimated,
    /// Read from the world's truth: for comparison studies only.
    Oracle,
}

/// Settings of one servo run, with documented defaults. Script option maps
/// deserialise straight into it (unknown keys are an error).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServoSettings {
    /// Run label in reports; default: the Jacobian mode's name.
    pub label: Option<String>,
    /// Jacobian model. Default `exact`.
    pub jacobian: JacobianMode,
    /// Gain `g` (1/s) of eq. 9. Default 0.5.
    pub gain: f64,
    /// Control rate (Hz); `dt = 1 / rate_hz`. Default 10 (the paper's loop).
    pub rate_hz: f64,
    /// Converged when every camera's `||s* - s||` is below `until_px`, or
    /// within `until_px` of its set-point residual once settled (module
    /// doc). Default 0.5.
    pub until_px: f64,
    /// Cycles without a new error minimum (by 0.1%) after which an error
    /// within `until_px` of the set-point residual counts as converged.
    /// Default 10.
    #[serde(deserialize_with = "count")]
    pub settle_cycles: usize,
    /// Stop after this many control cycles. Default 1000.
    #[serde(deserialize_with = "count")]
    pub max_steps: usize,
    /// Diverged when `||s* - s||` exceeds this multiple of its initial value.
    /// Default 10.
    pub diverge_ratio: f64,
    /// Stalled when the error has not reached a new minimum (by 0.1%) for
    /// `stall_cycles` cycles. 0 (the default) disables it: an error may grow
    /// for a long while and still converge (a constant Jacobian's overshoot).
    #[serde(deserialize_with = "count")]
    pub stall_cycles: usize,
    /// Default [`PoseSource::Estimated`].
    pub pose: PoseSource,
    /// Per-marker weights `W` (eq. 9); default all 1.
    pub weights: Option<Vec<f64>>,
    /// How several cameras combine. Default stacked least squares.
    pub stacking: Stacking,
    /// Arms: how the screw becomes joint rates when a limit binds. Default
    /// least squares.
    pub resolve: Option<ResolveMode>,
    /// Arms: joint-rate damping `lambda` (default 1e-4).
    pub damping: Option<f64>,
    /// Arms: margin kept inside the position limits, rad or m (default 0.01).
    pub margin: Option<f64>,
    /// Arms with obstacles: velocity dampers in the QP; absent: none.
    pub dampers: Option<vgrasp_core::collision::DamperSettings>,
    /// Arms: stopped as `stuck` when the direction-preserving scale stays
    /// below 1% for this many cycles. Default 20.
    #[serde(deserialize_with = "count")]
    pub stuck_cycles: usize,
}

impl Default for ServoSettings {
    fn default() -> Self {
        ServoSettings {
            label: None,
            jacobian: JacobianMode::Exact,
            gain: 0.5,
            rate_hz: 10.0,
            until_px: 0.5,
            settle_cycles: 10,
            max_steps: 1000,
            diverge_ratio: 10.0,
            stall_cycles: 0,
            pose: PoseSource::Estimated,
            weights: None,
            stacking: Stacking::LeastSquares,
            resolve: None,
            damping: None,
            margin: None,
            dampers: None,
            stuck_cycles: 20,
        }
    }
}

/// A count written as a number in a script (Rhai maps may hold it as a
/// float): a non-negative whole number.
pub(crate) fn count<'de, D: serde::Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
    let x = <f64 as Deserialize>::deserialize(d)?;
    if x >= 0.0 && x.fract() == 0.0 && x < 1e12 {
        Ok(x as usize)
    } else {
        Err(serde::de::Error::custom(format!("expected a non-negative whole number, got {x}")))
    }
}

/// Settings that must be finite and positive, and a cycle budget within
/// [`MAX_STEPS`] (shared by the servo's and the moves' settings).
pub(crate) fn check_settings(positive: &[(&'static str, f64)], max_steps: usize) -> Result<(), ControllerError> {
    for &(name, value) in positive {
        if !(value.is_finite() && value > 0.0) {
            return Err(ControllerError::InvalidSetting { name, value, why: "must be finite and > 0" });
        }
    }
    if max_steps == 0 || max_steps > MAX_STEPS {
        return Err(ControllerError::InvalidSetting {
            name: "max_steps",
            value: max_steps as f64,
            why: "must be between 1 and 1000000 (a runaway guard)",
        });
    }
    Ok(())
}

impl ServoSettings {
    /// Rejects non-positive or non-finite values.
    pub fn validate(&self) -> Result<(), ControllerError> {
        let positive = [
            ("gain", self.gain),
            ("rate_hz", self.rate_hz),
            ("until_px", self.until_px),
            ("diverge_ratio", self.diverge_ratio),
        ];
        check_settings(&positive, self.max_steps)
    }

    /// The control period `1 / rate_hz`, s.
    pub fn dt(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// The run label: `label`, or else the Jacobian mode's name.
    pub fn label(&self) -> String {
        self.label.clone().unwrap_or_else(|| self.jacobian.as_str().to_string())
    }

    /// Whether an arm-only setting is given.
    pub fn has_arm_settings(&self) -> bool {
        self.resolve.is_some() || self.damping.is_some() || self.margin.is_some() || self.dampers.is_some()
    }
}
