//! The trainer's settings: the fields of the Python `TrainerConfig` the core reads, with their checks.

use serde::{Deserialize, Serialize};

use crate::airl::{DiscSettings, Potential};
use crate::config_err;
use crate::error::Result;
use crate::reward::{check_level_from, check_level_weight, LEGACY_LEVEL_WEIGHT};

/// The settings the core reads: the fields of the Python `TrainerConfig` dataclass (`phirl_gym/config.py`)
/// that are not marked Python-only. Names, defaults and documentation live there; this struct is parsed
/// from `TrainerConfig.core_json()` by serde, every field required and none unknown, so a field added on
/// one side only is refused by name. The shaping fields are read by `shaping.rs`.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TrainerConfig {
    pub hidden: Vec<usize>,
    pub gamma: f32,
    /// Files written before this field existed paid the level at [`LEGACY_LEVEL_WEIGHT`]: they load so.
    #[serde(default = "legacy_level_weight")]
    pub level_weight: f32,
    /// Files written before this field existed had no `f_neg_top`: they load with the default.
    #[serde(default = "default_level_from")]
    pub level_from: f32,
    pub seed: u64,
    pub normalize_obs: bool,
    pub disc_lr: f32,
    pub shape_lr: f32,
    pub adam_betas: (f32, f32),
    pub adam_eps: f32,
    pub weight_decay: f32,
    /// Files written before this field existed did not decay `h`: they load so.
    #[serde(default)]
    pub potential_decay: f32,
    /// Files written before this field existed trained `h` with the discriminator: they load so.
    #[serde(default = "yes")]
    pub disc_trains_potential: bool,
    /// Files written before this field existed had `h` in the discriminator's logit: they load so.
    #[serde(default = "yes")]
    pub disc_sees_potential: bool,
    pub n_disc: usize,
    pub n_shape: usize,
    pub disc_batch_size: usize,
    pub label_smoothing: f32,
    /// Files written before this field existed had no gradient penalty: they load so.
    #[serde(default)]
    pub grad_penalty: f32,
    pub demos_per_step: usize,
    pub w_r: f32,
    pub w_rr: f32,
    pub w_phi: f32,
    pub w_rank: f32,
    pub progress_scale: f32,
    /// Files written before this field existed fitted `h` at scale 1: they load so.
    #[serde(default = "one")]
    pub potential_scale: f32,
    pub success_threshold: f32,
    pub rank_margin: f32,
    /// Trainer files written before this field existed compared pairs within a demo: they load so.
    #[serde(default = "PhiPairs::within_demos")]
    pub phi_pairs: PhiPairs,
    /// Files written before this field existed shaped segment sums of `g`: they load so.
    #[serde(default = "ShapeTarget::reward_only")]
    pub shape_target: ShapeTarget,
    /// Files written before this field existed used the BCE forms: they load so.
    #[serde(default = "ShapeForm::paper")]
    pub shape_form: ShapeForm,
}

/// The form of eq. 5 and 7 (`TrainerConfig.shape_form`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ShapeForm {
    /// BCE against `σ(κ·progress)`: fits values on the scale `κ` sets.
    Bce,
    /// `1 − ρ`, Pearson's correlation pooled over the step: only the order and proportions count, not
    /// the scale, so the discriminator keeps its own.
    Corr,
}

impl ShapeForm {
    fn paper() -> Self {
        ShapeForm::Bce
    }
}

fn yes() -> bool {
    true
}

fn one() -> f32 {
    1.0
}

fn legacy_level_weight() -> f32 {
    LEGACY_LEVEL_WEIGHT
}

fn default_level_from() -> f32 {
    0.8
}

/// What the segment returns of eq. 5, 6 and 8 sum (`TrainerConfig.shape_target`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ShapeTarget {
    /// `Σ g(ŝ_t)` over the segment's steps.
    G,
    /// `Σ f = Σ g(ŝ_t) + γ h(ŝ_{t+1}) − h(ŝ_t)`: AIRL's per-step reward without `log π` (the potential
    /// part telescopes, up to discounting, to `γ h(end) − h(start)`).
    F,
}

impl ShapeTarget {
    fn reward_only() -> Self {
        ShapeTarget::G
    }
}

/// Which boundary pairs eq. 7 compares (`TrainerConfig.phi_pairs`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PhiPairs {
    /// Pairs of boundaries of one demo (the paper's reading): each demo's offset of `h` stays free.
    Demo,
    /// Every pair of the step's boundaries, across demos: one global order of `h` by progress.
    All,
}

impl PhiPairs {
    fn within_demos() -> Self {
        PhiPairs::Demo
    }
}

impl TrainerConfig {
    /// Parses and validates a JSON object with exactly the fields above. Errors name the field: a missing
    /// or unknown one, or the one whose value has the wrong type.
    pub fn from_json(text: &str) -> Result<Self> {
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| config_err!("trainer config is not valid JSON: {e}"))?;
        if !value.is_object() {
            return Err(config_err!("trainer config must be a JSON object"));
        }
        let config: TrainerConfig = serde_path_to_error::deserialize(value).map_err(|e| {
            let path = e.path().to_string();
            match path.as_str() {
                "." => config_err!("trainer config: {}", e.inner()),
                _ => config_err!("trainer config field '{path}': {}", e.inner()),
            }
        })?;
        config.validate()?;
        Ok(config)
    }

    /// The JSON `from_json` reads; f32 values are written as their shortest decimals (0.99, not
    /// 0.9900000095367432).
    pub fn to_json(&self) -> Result<String> {
        serde_json::to_string(self).map_err(|e| config_err!("cannot write the trainer config: {e}"))
    }

    pub(crate) fn validate(&self) -> Result<()> {
        let positive = [
            ("disc_lr", self.disc_lr),
            ("shape_lr", self.shape_lr),
            ("adam_eps", self.adam_eps),
            ("progress_scale", self.progress_scale),
            ("potential_scale", self.potential_scale),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(config_err!("{name} must be a positive number, got {v}"));
            }
        }
        let (b1, b2) = self.adam_betas;
        if !((0.0..1.0).contains(&b1) && (0.0..1.0).contains(&b2)) {
            return Err(config_err!("adam_betas must lie in [0, 1), got ({b1}, {b2})"));
        }
        let non_negative = [
            ("weight_decay", self.weight_decay),
            ("potential_decay", self.potential_decay),
            ("w_r", self.w_r),
            ("w_rr", self.w_rr),
            ("w_phi", self.w_phi),
            ("w_rank", self.w_rank),
            ("rank_margin", self.rank_margin),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(config_err!("{name} must be a non-negative number, got {v}"));
            }
        }
        if !(self.grad_penalty.is_finite() && self.grad_penalty >= 0.0) {
            return Err(config_err!("grad_penalty must be a finite number >= 0, got {}", self.grad_penalty));
        }
        if !(0.0..1.0).contains(&self.label_smoothing) {
            return Err(config_err!("label_smoothing must lie in [0, 1), got {}", self.label_smoothing));
        }
        if !(0.0..=100.0).contains(&self.success_threshold) {
            return Err(config_err!("success_threshold must lie in [0, 100], got {}", self.success_threshold));
        }
        if self.demos_per_step == 0 {
            return Err(config_err!("demos_per_step must be at least 1"));
        }
        if self.disc_trains_potential && !self.disc_sees_potential {
            return Err(config_err!("disc_trains_potential needs disc_sees_potential (h is not in the logit)"));
        }
        check_level_weight(self.level_weight)?;
        check_level_from(self.level_from)
    }

    /// The settings of the discriminator loss: smoothing, how the potential takes part, the penalty.
    pub fn disc_settings(&self) -> DiscSettings {
        let potential = match (self.disc_sees_potential, self.disc_trains_potential) {
            (false, _) => Potential::Absent,
            (true, false) => Potential::Fixed,
            (true, true) => Potential::Trained,
        };
        DiscSettings { label_smoothing: self.label_smoothing, potential, grad_penalty: self.grad_penalty }
    }

    pub fn shaping_enabled(&self) -> bool {
        [self.w_r, self.w_rr, self.w_phi, self.w_rank].iter().any(|&w| w != 0.0)
    }
}
