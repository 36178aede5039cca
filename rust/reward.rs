//! The AIRL state-only shaped reward net: `f(s, a, s') = g(ŝ) + γ(1 − terminated)·h(ŝ') − h(ŝ)`.

use ndarray::{Array1, Array2, ArrayView1, ArrayView2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::error::Result;
use crate::nn::{Mlp, RunningNorm};
use crate::{config_err, shape_err, value_err};

/// Weight of the potential's level in [`PolicyReward::FNegLevel`] of nets and trainer files written before
/// it was a setting (`TrainerConfig.level_weight`), and of a net built without one.
pub const LEGACY_LEVEL_WEIGHT: f32 = 0.1;

/// The reward a policy is trained on (`RunConfig.reward`): `f = g + γh' − h`; `g`; `f_neg = log σ(g) +
/// γh' − h` (never above the potential part); `f_neg_level = log σ(g) + γĥ' − ĥ + w·ĥ'`, with `ĥ` the
/// potential at the state clipped to the demonstrations' range and `w` = [`RewardNet::level_weight`];
/// `f_neg_top = log σ(g) + γĥ' − ĥ + w·max(ĥ' − t, 0)`, the level paid only above the threshold `t` of
/// [`RewardNet::level_threshold`] (near success); or `gail = −log(1 − σ(g)) = softplus(g)`, GAIL's reward of
/// a discriminator whose logit is `g` alone (a net that reads the action too, `D(s, a) = σ(g(s, a))`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PolicyReward {
    F,
    G,
    FNeg,
    FNegLevel,
    FNegTop,
    Gail,
}

impl PolicyReward {
    /// Every kind with its name, in the order users see them.
    pub const ALL: [(&'static str, PolicyReward); 6] = [
        ("f", PolicyReward::F),
        ("g", PolicyReward::G),
        ("f_neg", PolicyReward::FNeg),
        ("f_neg_level", PolicyReward::FNegLevel),
        ("f_neg_top", PolicyReward::FNegTop),
        ("gail", PolicyReward::Gail),
    ];

    pub fn parse(name: &str) -> Result<Self> {
        match Self::ALL.iter().find(|(n, _)| *n == name) {
            Some((_, kind)) => Ok(*kind),
            None => {
                let names: Vec<&str> = Self::ALL.iter().map(|(n, _)| *n).collect();
                Err(config_err!("reward kind must be one of {names:?}, got {name:?}"))
            }
        }
    }
}

/// `log σ(x) = −softplus(−x)`, stable for large `|x|`.
fn log_sigmoid(x: f32) -> f32 {
    x.min(0.0) - (-x.abs()).exp().ln_1p()
}

/// `softplus(x) = log(1 + eˣ) = −log(1 − σ(x))`, stable for large `|x|`.
fn softplus(x: f32) -> f32 {
    -log_sigmoid(-x)
}

/// The trainable tensors: reward MLP `g` and potential MLP `h`. Gradients and Adam moments use the
/// same type.
#[derive(Clone, Debug, PartialEq)]
pub struct NetParams {
    pub reward: Mlp,
    pub potential: Mlp,
}

impl NetParams {
    pub fn zeros_like(&self) -> Self {
        NetParams { reward: self.reward.zeros_like(), potential: self.potential.zeros_like() }
    }

    /// `(name, shape, data)` of every tensor in state-dict order: `reward.*` then `potential.*`.
    pub fn named_tensors(&self) -> Vec<(String, Vec<usize>, &[f32])> {
        let mut out = Vec::new();
        for (prefix, mlp) in [("reward", &self.reward), ("potential", &self.potential)] {
            out.extend(mlp.tensors().into_iter().map(|(n, shape, d)| (format!("{prefix}.{n}"), shape, d)));
        }
        out
    }

    pub fn slices(&self) -> Vec<&[f32]> {
        self.named_tensors().into_iter().map(|(_, _, d)| d).collect()
    }

    pub fn slices_mut(&mut self) -> Vec<&mut [f32]> {
        let mut out = self.reward.slices_mut();
        out.extend(self.potential.slices_mut());
        out
    }
}

/// The per-dimension range of the demonstrations' states (raw, not normalised).
#[derive(Clone, Debug, PartialEq)]
pub struct StateRange {
    pub low: Array1<f32>,
    pub high: Array1<f32>,
}

/// Where `f_neg_top` starts paying the level.
#[derive(Clone, Debug, PartialEq)]
pub enum LevelThreshold {
    /// The fraction `from` of the way from the mean clipped potential of the demonstrations' first states
    /// (`start`) to that of the successful demonstrations' last states (`end`), under the net's current
    /// `h`, so it follows `h` as it trains. Labels take no part: AIRL's nets get it too.
    Anchored { start: Array2<f32>, end: Array2<f32>, from: f32 },
    /// The value an anchored threshold had when the net was saved.
    Fixed(f32),
}

/// Reward MLP `g`, potential MLP `h`, the input normaliser and, once set, the demonstrations' range.
#[derive(Clone, Debug, PartialEq)]
pub struct RewardNet {
    pub obs_dim: usize,
    pub hidden: Vec<usize>,
    pub gamma: f32,
    /// Weight of the potential's level in `f_neg_level` (set with [`Self::with_level_weight`]).
    pub level_weight: f32,
    pub obs_keys: Option<Vec<String>>,
    pub params: NetParams,
    pub norm: RunningNorm,
    pub demo_range: Option<StateRange>,
    /// Where `f_neg_top` starts paying the level (set with [`Self::set_level_anchors`]).
    pub level_threshold: Option<LevelThreshold>,
}

impl RewardNet {
    /// A fresh net; `g` then `h` are initialised from one ChaCha8 stream seeded with `seed`.
    pub fn new(obs_dim: usize, hidden: &[usize], gamma: f32, seed: u64, obs_keys: Option<Vec<String>>) -> Result<Self> {
        validate_architecture(obs_dim, hidden, gamma, obs_keys.as_deref())?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let reward = Mlp::init(obs_dim, hidden, &mut rng);
        let potential = Mlp::init(obs_dim, hidden, &mut rng);
        Ok(RewardNet {
            obs_dim,
            hidden: hidden.to_vec(),
            gamma,
            level_weight: LEGACY_LEVEL_WEIGHT,
            obs_keys,
            params: NetParams { reward, potential },
            norm: RunningNorm::new(obs_dim),
            demo_range: None,
            level_threshold: None,
        })
    }

    /// This net with `f_neg_level`'s level weight `weight` (a finite number >= 0).
    pub fn with_level_weight(mut self, weight: f32) -> Result<Self> {
        check_level_weight(weight)?;
        self.level_weight = weight;
        Ok(self)
    }

    /// Sets [`Self::demo_range`] to the per-dimension minimum and maximum of the rows of `states`.
    pub fn set_demo_range(&mut self, states: &ArrayView2<f32>) -> Result<()> {
        self.check_obs("states", states)?;
        if states.nrows() == 0 {
            return Err(value_err!("states must hold at least one row"));
        }
        let fold = |init: f32, pick: fn(f32, f32) -> f32| states.fold_axis(ndarray::Axis(0), init, |&a, &b| pick(a, b));
        self.demo_range =
            Some(StateRange { low: fold(f32::INFINITY, f32::min), high: fold(f32::NEG_INFINITY, f32::max) });
        Ok(())
    }

    /// Anchors [`Self::level_threshold`]: `start` holds the demonstrations' first states, `end` the
    /// successful demonstrations' last states, `from` lies in [0, 1).
    pub fn set_level_anchors(&mut self, start: &ArrayView2<f32>, end: &ArrayView2<f32>, from: f32) -> Result<()> {
        check_level_from(from)?;
        for (field, states) in [("start", start), ("end", end)] {
            self.check_obs(field, states)?;
            if states.nrows() == 0 {
                return Err(value_err!("level anchors {field} must hold at least one state"));
            }
        }
        self.level_threshold = Some(LevelThreshold::Anchored { start: start.to_owned(), end: end.to_owned(), from });
        Ok(())
    }

    /// The potential above which `f_neg_top` pays the level (see [`LevelThreshold`]); None without anchors.
    pub fn level_threshold_value(&self) -> Option<f32> {
        match &self.level_threshold {
            None => None,
            Some(LevelThreshold::Fixed(t)) => Some(*t),
            Some(LevelThreshold::Anchored { start, end, from }) => {
                let mean =
                    |s: &Array2<f32>| self.params.potential.forward(&self.clipped_inputs(&s.view()).view()).mean();
                let (h0, h1) = (mean(start).unwrap_or(0.0), mean(end).unwrap_or(0.0));
                Some(h0 + from * (h1 - h0))
            }
        }
    }

    /// `h(ŝ)` of each row clipped, per dimension, to [`Self::demo_range`]: flat beyond the demonstrated
    /// range, where `h` was never fitted. Without a range it is [`Self::potential`].
    pub fn clipped_potential(&self, obs: &ArrayView2<f32>) -> Result<Array1<f32>> {
        self.check_obs("obs", obs)?;
        Ok(self.params.potential.forward(&self.clipped_inputs(obs).view()))
    }

    /// The normalised rows of `obs` clipped, per dimension, to [`Self::demo_range`] (unchecked).
    fn clipped_inputs(&self, obs: &ArrayView2<f32>) -> Array2<f32> {
        let Some(range) = &self.demo_range else { return self.normalize(obs) };
        let clipped = ndarray::Zip::from(obs)
            .and_broadcast(&range.low)
            .and_broadcast(&range.high)
            .map_collect(|&v, &lo, &hi| v.clamp(lo, hi));
        self.normalize(&clipped.view())
    }

    pub fn normalize(&self, obs: &ArrayView2<f32>) -> Array2<f32> {
        self.norm.apply(obs)
    }

    /// `g(ŝ)`.
    pub fn reward(&self, obs: &ArrayView2<f32>) -> Result<Array1<f32>> {
        self.check_obs("obs", obs)?;
        Ok(self.params.reward.forward(&self.normalize(obs).view()))
    }

    /// `h(ŝ)`.
    pub fn potential(&self, obs: &ArrayView2<f32>) -> Result<Array1<f32>> {
        self.check_obs("obs", obs)?;
        Ok(self.params.potential.forward(&self.normalize(obs).view()))
    }

    /// `f(s, a, s')`; `terminated` is 0 or 1 per row.
    pub fn shaped(
        &self,
        obs: &ArrayView2<f32>,
        next_obs: &ArrayView2<f32>,
        terminated: &ArrayView1<f32>,
    ) -> Result<Array1<f32>> {
        self.policy_reward(PolicyReward::F, obs, next_obs, terminated)
    }

    /// The reward of `kind` for each transition (see [`PolicyReward`]); `terminated` is 0 or 1 per row.
    pub fn policy_reward(
        &self,
        kind: PolicyReward,
        obs: &ArrayView2<f32>,
        next_obs: &ArrayView2<f32>,
        terminated: &ArrayView1<f32>,
    ) -> Result<Array1<f32>> {
        self.check_obs("obs", obs)?;
        self.check_obs("next_obs", next_obs)?;
        check_same_len(obs.nrows(), &[("next_obs", next_obs.nrows()), ("terminated", terminated.len())])?;
        check_finite("terminated", terminated.iter())?;
        let x = self.normalize(obs);
        let g = self.params.reward.forward(&x.view());
        let (x, x_next) = match kind {
            PolicyReward::G => return Ok(g),
            PolicyReward::Gail => return Ok(g.mapv(softplus)),
            PolicyReward::FNegLevel | PolicyReward::FNegTop => {
                (self.clipped_inputs(obs), self.clipped_inputs(next_obs))
            }
            PolicyReward::F | PolicyReward::FNeg => (x, self.normalize(next_obs)),
        };
        let (h, h_next) = (self.params.potential.forward(&x.view()), self.params.potential.forward(&x_next.view()));
        let (level, floor) = match kind {
            PolicyReward::FNegLevel => (self.level_weight, f32::NEG_INFINITY),
            PolicyReward::FNegTop => (self.level_weight, self.level_threshold_value().ok_or_else(|| {
                config_err!("reward kind f_neg_top needs the net's level threshold: none was set (Trainer.set_level_anchors)")
            })?),
            _ => (0.0, f32::NEG_INFINITY),
        };
        let paid = |hn: f32| if floor == f32::NEG_INFINITY { hn } else { (hn - floor).max(0.0) };
        let gamma = self.gamma;
        let step = |g: f32| if kind == PolicyReward::F { g } else { log_sigmoid(g) };
        Ok(ndarray::Zip::from(&g)
            .and(&h)
            .and(&h_next)
            .and(terminated)
            .map_collect(|&g, &h, &hn, &d| step(g) + gamma * (1.0 - d) * hn - h + level * paid(hn)))
    }

    /// This net moved `rate` of the way toward `target` (a Polyak average): every tensor, and the
    /// normaliser's mean and variance, become `(1 − rate)·self + rate·target`; the normaliser's count and
    /// the demonstrations' range are `target`'s. `rate` 1 gives a copy of `target`.
    pub fn moved_toward(&self, target: &RewardNet, rate: f32) -> Result<RewardNet> {
        if !(rate > 0.0 && rate <= 1.0) {
            return Err(config_err!("rate must be in (0, 1], got {rate}"));
        }
        if (self.obs_dim, &self.hidden, self.gamma) != (target.obs_dim, &target.hidden, target.gamma) {
            return Err(config_err!(
                "cannot average reward nets of different shape: obs_dim {}, hidden {:?}, gamma {} against {}, {:?}, {}",
                self.obs_dim,
                self.hidden,
                self.gamma,
                target.obs_dim,
                target.hidden,
                target.gamma
            ));
        }
        if rate == 1.0 {
            return Ok(target.clone());
        }
        let toward = |v: &mut f32, t: &f32| *v += rate * (t - *v);
        let mut out = self.clone();
        for (own, other) in out.params.slices_mut().into_iter().zip(target.params.slices()) {
            own.iter_mut().zip(other).for_each(|(v, t)| toward(v, t));
        }
        out.norm.mean.zip_mut_with(&target.norm.mean, toward);
        out.norm.var.zip_mut_with(&target.norm.var, toward);
        out.norm.count = target.norm.count;
        out.demo_range = target.demo_range.clone();
        out.level_weight = target.level_weight;
        out.level_threshold = target.level_threshold.clone();
        Ok(out)
    }

    /// Checks width and finiteness of an observation batch named `field`.
    pub fn check_obs(&self, field: &str, obs: &ArrayView2<f32>) -> Result<()> {
        if obs.ncols() != self.obs_dim {
            return Err(shape_err!(
                "{field} has width {} but the reward net expects obs_dim {} (shape {:?})",
                obs.ncols(),
                self.obs_dim,
                obs.shape()
            ));
        }
        check_finite(field, obs.iter())
    }
}

/// `f_neg_top`'s `level_from` must lie in [0, 1).
pub fn check_level_from(from: f32) -> Result<()> {
    if !(0.0..1.0).contains(&from) {
        return Err(config_err!("level_from must lie in [0, 1), got {from}"));
    }
    Ok(())
}

/// `f_neg_level`'s level weight must be a finite number >= 0.
pub fn check_level_weight(weight: f32) -> Result<()> {
    if !(weight.is_finite() && weight >= 0.0) {
        return Err(config_err!("level_weight must be a finite number >= 0, got {weight}"));
    }
    Ok(())
}

fn validate_architecture(obs_dim: usize, hidden: &[usize], gamma: f32, obs_keys: Option<&[String]>) -> Result<()> {
    if obs_dim == 0 {
        return Err(config_err!("obs_dim must be positive"));
    }
    if hidden.is_empty() || hidden.contains(&0) {
        return Err(config_err!("hidden must be a non-empty list of positive widths, got {hidden:?}"));
    }
    if !(0.0..=1.0).contains(&gamma) {
        return Err(config_err!("gamma must be in [0, 1], got {gamma}"));
    }
    if let Some(keys) = obs_keys {
        if keys.is_empty() {
            return Err(config_err!("obs_keys, when given, must not be empty"));
        }
    }
    Ok(())
}

/// Errors naming the first of `values` that is NaN or infinite.
pub fn check_finite<'a>(field: &str, values: impl Iterator<Item = &'a f32>) -> Result<()> {
    for (i, v) in values.enumerate() {
        if !v.is_finite() {
            return Err(value_err!("{field} contains a non-finite value ({v}) at flat index {i}"));
        }
    }
    Ok(())
}

/// Errors when any named length differs from `n` (the length of the first array).
pub fn check_same_len(n: usize, others: &[(&str, usize)]) -> Result<()> {
    for (name, len) in others {
        if *len != n {
            return Err(shape_err!("batch size mismatch: obs has {n} rows but {name} has {len}"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn each_policy_reward_is_its_formula_of_the_heads() {
        let mut net = RewardNet::new(2, &[4], 0.9, 3, None).and_then(|n| n.with_level_weight(0.37)).expect("valid");
        net.set_demo_range(&array![[-0.5f32, -0.5], [0.5, 0.5]].view()).expect("ok");
        let obs = array![[0.1f32, 0.2], [0.3, -0.4], [2.0, 0.0]];
        let next = array![[1.0f32, 2.0], [-1.0, 0.5], [0.0, -3.0]];
        let done = array![0.0f32, 1.0, 0.0];
        let (g, h, hn) = (
            net.reward(&obs.view()).expect("ok"),
            net.potential(&obs.view()).expect("ok"),
            net.potential(&next.view()).expect("ok"),
        );
        let (hc, hcn) =
            (net.clipped_potential(&obs.view()).expect("ok"), net.clipped_potential(&next.view()).expect("ok"));
        let reward = |kind| net.policy_reward(kind, &obs.view(), &next.view(), &done.view()).expect("ok");
        let (f, g_only, f_neg, level, gail) = (
            reward(PolicyReward::F),
            reward(PolicyReward::G),
            reward(PolicyReward::FNeg),
            reward(PolicyReward::FNegLevel),
            reward(PolicyReward::Gail),
        );
        for i in 0..3 {
            let live = 1.0 - done[i];
            let log_sig = -(1.0 + (-g[i]).exp()).ln();
            assert!((f[i] - (g[i] + 0.9 * live * hn[i] - h[i])).abs() < 1e-5);
            assert_eq!(g_only[i], g[i]);
            assert!((gail[i] - (1.0 + g[i].exp()).ln()).abs() < 1e-5);
            assert!((f_neg[i] - (log_sig + 0.9 * live * hn[i] - h[i])).abs() < 1e-5);
            let expected = log_sig + 0.9 * live * hcn[i] - hc[i] + 0.37 * hcn[i];
            assert!((level[i] - expected).abs() < 1e-5);
        }
    }

    #[test]
    fn the_top_level_pays_only_above_its_anchored_threshold() {
        let mut net = RewardNet::new(2, &[4], 0.9, 3, None).and_then(|n| n.with_level_weight(0.37)).expect("valid");
        net.set_demo_range(&array![[-0.5f32, -0.5], [0.5, 0.5]].view()).expect("ok");
        let (start, end) = (array![[0.1f32, -0.2], [0.0, 0.3]], array![[0.4f32, 0.4]]);
        net.set_level_anchors(&start.view(), &end.view(), 0.6).expect("ok");
        let mean = |s: &Array2<f32>| net.clipped_potential(&s.view()).expect("ok").mean().expect("rows");
        let t = mean(&start) + 0.6 * (mean(&end) - mean(&start));
        assert!((net.level_threshold_value().expect("anchored") - t).abs() < 1e-6);
        let obs = array![[0.1f32, 0.2], [0.3, -0.4], [2.0, 0.0], [0.4, 0.4]];
        let next = array![[1.0f32, 2.0], [-1.0, 0.5], [0.0, -3.0], [0.4, 0.4]];
        let done = array![0.0f32, 1.0, 0.0, 0.0];
        let top = net.policy_reward(PolicyReward::FNegTop, &obs.view(), &next.view(), &done.view()).expect("ok");
        let (g, hc, hcn) = (
            net.reward(&obs.view()).expect("ok"),
            net.clipped_potential(&obs.view()).expect("ok"),
            net.clipped_potential(&next.view()).expect("ok"),
        );
        for i in 0..4 {
            let log_sig = -(1.0 + (-g[i]).exp()).ln();
            let expected = log_sig + 0.9 * (1.0 - done[i]) * hcn[i] - hc[i] + 0.37 * (hcn[i] - t).max(0.0);
            assert!((top[i] - expected).abs() < 1e-5);
        }
        // The threshold follows h: a net moved elsewhere has another.
        let other = RewardNet::new(2, &[4], 0.9, 4, None).expect("valid");
        let mut moved = net.moved_toward(&other, 1.0).expect("ok");
        moved.level_threshold = net.level_threshold.clone();
        assert_ne!(moved.level_threshold_value(), net.level_threshold_value());
    }

    #[test]
    fn the_top_level_needs_anchors_of_the_net_s_width_and_a_fraction_in_range() {
        let mut net = RewardNet::new(2, &[4], 0.9, 3, None).expect("valid");
        let obs = array![[0.1f32, 0.2]];
        let err = net.policy_reward(PolicyReward::FNegTop, &obs.view(), &obs.view(), &array![0.0f32].view());
        assert!(err.expect_err("no anchors").to_string().contains("f_neg_top"));
        for bad in [-0.1f32, 1.0, f32::NAN] {
            let err = net.set_level_anchors(&obs.view(), &obs.view(), bad).expect_err("refused");
            assert!(err.to_string().contains("level_from"), "{err}");
        }
        let wide = array![[0.1f32, 0.2, 0.3]];
        assert!(net
            .set_level_anchors(&wide.view(), &obs.view(), 0.5)
            .expect_err("width")
            .to_string()
            .contains("start"));
        let empty = Array2::<f32>::zeros((0, 2));
        assert!(net.set_level_anchors(&obs.view(), &empty.view(), 0.5).expect_err("empty").to_string().contains("end"));
        assert_eq!(net.level_threshold, None);
    }

    #[test]
    fn a_level_weight_that_is_negative_or_not_finite_is_refused_by_name() {
        for bad in [-0.1f32, f32::NAN, f32::INFINITY] {
            let err = RewardNet::new(2, &[4], 0.9, 3, None).and_then(|n| n.with_level_weight(bad));
            assert!(format!("{:?}", err.expect_err("refused")).contains("level_weight"));
        }
    }

    #[test]
    fn log_sigmoid_stays_finite_and_never_positive() {
        for x in [-200.0f32, -20.0, -1.0, 0.0, 1.0, 20.0, 200.0] {
            let y = log_sigmoid(x);
            assert!(y.is_finite() && y <= 0.0, "log σ({x}) = {y}");
        }
        assert!((log_sigmoid(0.0) + std::f32::consts::LN_2).abs() < 1e-6);
        assert!((log_sigmoid(-200.0) + 200.0).abs() < 1e-3);
    }

    #[test]
    fn softplus_stays_finite_and_never_negative() {
        for x in [-200.0f32, -20.0, -1.0, 0.0, 1.0, 20.0, 200.0] {
            let y = softplus(x);
            assert!(y.is_finite() && y >= 0.0, "softplus({x}) = {y}");
        }
        assert!((softplus(0.0) - std::f32::consts::LN_2).abs() < 1e-6);
        assert!((softplus(200.0) - 200.0).abs() < 1e-3);
    }

    #[test]
    fn policy_reward_kinds_parse_by_name_and_unknown_names_are_errors() {
        for (name, kind) in PolicyReward::ALL {
            assert_eq!(PolicyReward::parse(name).expect("known"), kind);
        }
        let err = PolicyReward::parse("f_pos").expect_err("unknown").to_string();
        assert!(err.contains("f_neg_level") && err.contains("f_pos"), "{err}");
    }

    #[test]
    fn every_policy_reward_checks_terminated() {
        let net = RewardNet::new(2, &[4], 0.9, 0, None).expect("valid");
        let obs = array![[0.1f32, 0.2], [0.3, -0.4]];
        for (_, kind) in PolicyReward::ALL {
            let short = net.policy_reward(kind, &obs.view(), &obs.view(), &array![0.0f32].view());
            assert!(short.expect_err("short").to_string().contains("terminated"));
            let nan = net.policy_reward(kind, &obs.view(), &obs.view(), &array![0.0f32, f32::NAN].view());
            assert!(nan.expect_err("nan").to_string().contains("terminated"));
        }
    }

    #[test]
    fn terminated_transitions_drop_the_next_potential() {
        let net = RewardNet::new(2, &[4], 0.9, 0, None).expect("valid");
        let obs = array![[0.1f32, 0.2], [0.3, -0.4]];
        let next = array![[1.0f32, 2.0], [-1.0, 0.5]];
        let f_live = net.shaped(&obs.view(), &next.view(), &array![0.0f32, 0.0].view()).expect("ok");
        let f_done = net.shaped(&obs.view(), &next.view(), &array![1.0f32, 1.0].view()).expect("ok");
        let g = net.reward(&obs.view()).expect("ok");
        let h = net.potential(&obs.view()).expect("ok");
        let h_next = net.potential(&next.view()).expect("ok");
        for i in 0..2 {
            assert!((f_done[i] - (g[i] - h[i])).abs() < 1e-6);
            assert!((f_live[i] - (g[i] + 0.9 * h_next[i] - h[i])).abs() < 1e-6);
        }
    }

    #[test]
    fn moving_toward_a_net_averages_every_tensor_and_the_normaliser() {
        let mut own = RewardNet::new(2, &[4], 0.9, 0, None).expect("valid");
        let mut target = RewardNet::new(2, &[4], 0.9, 1, None).expect("valid");
        own.norm.update(&array![[0.0f32, 1.0], [2.0, 3.0]].view());
        target.norm.update(&array![[4.0f32, -1.0], [6.0, 5.0], [1.0, 1.0]].view());
        let moved = own.moved_toward(&target, 0.25).expect("same shape");
        for ((m, o), t) in moved.params.slices().iter().zip(own.params.slices()).zip(target.params.slices()) {
            for ((&m, &o), &t) in m.iter().zip(o).zip(t) {
                assert!((m - (0.75 * o + 0.25 * t)).abs() < 1e-6);
            }
        }
        for j in 0..2 {
            assert!((moved.norm.mean[j] - (0.75 * own.norm.mean[j] + 0.25 * target.norm.mean[j])).abs() < 1e-6);
            assert!((moved.norm.var[j] - (0.75 * own.norm.var[j] + 0.25 * target.norm.var[j])).abs() < 1e-5);
        }
        assert_eq!(own.moved_toward(&target, 1.0).expect("same shape"), target);
    }

    #[test]
    fn moving_toward_needs_the_same_shape_and_a_rate_in_range() {
        let own = RewardNet::new(2, &[4], 0.9, 0, None).expect("valid");
        assert!(own.moved_toward(&RewardNet::new(2, &[5], 0.9, 0, None).expect("valid"), 0.5).is_err());
        assert!(own.moved_toward(&RewardNet::new(3, &[4], 0.9, 0, None).expect("valid"), 0.5).is_err());
        assert!(own.moved_toward(&RewardNet::new(2, &[4], 0.8, 0, None).expect("valid"), 0.5).is_err());
        for rate in [0.0, -0.1, 1.5, f32::NAN] {
            assert!(own.moved_toward(&own, rate).is_err());
        }
    }

    #[test]
    fn the_clipped_potential_is_flat_beyond_the_demonstrated_range() {
        let mut net = RewardNet::new(2, &[8], 0.9, 0, None).expect("valid");
        let obs = array![[0.5f32, 3.0], [-2.0, 0.25], [0.0, 1.0]];
        assert_eq!(net.clipped_potential(&obs.view()).expect("ok"), net.potential(&obs.view()).expect("ok"));
        net.set_demo_range(&array![[0.0f32, 1.0], [1.0, 0.0], [0.25, 0.5]].view()).expect("ok");
        let range = net.demo_range.clone().expect("set");
        assert_eq!((range.low, range.high), (array![0.0f32, 0.0], array![1.0f32, 1.0]));
        let inside = array![[0.5f32, 1.0], [0.0, 0.25], [0.0, 1.0]];
        assert_eq!(net.clipped_potential(&obs.view()).expect("ok"), net.potential(&inside.view()).expect("ok"));
        let mut target = RewardNet::new(2, &[8], 0.9, 1, None).expect("valid");
        assert_eq!(target.moved_toward(&net, 0.5).expect("same shape").demo_range, net.demo_range);
        target.set_demo_range(&array![[3.0f32, 3.0]].view()).expect("ok");
        assert_eq!(net.moved_toward(&target, 0.5).expect("same shape").demo_range, target.demo_range);
    }

    #[test]
    fn a_demo_range_needs_finite_rows_of_the_net_s_width() {
        let mut net = RewardNet::new(2, &[4], 0.9, 0, None).expect("valid");
        assert!(net.set_demo_range(&Array2::<f32>::zeros((0, 2)).view()).is_err());
        assert!(net.set_demo_range(&array![[1.0f32, 2.0, 3.0]].view()).is_err());
        assert!(net.set_demo_range(&array![[f32::NAN, 2.0]].view()).is_err());
        assert_eq!(net.demo_range, None);
        assert!(net.clipped_potential(&array![[1.0f32]].view()).is_err());
    }

    #[test]
    fn bad_inputs_are_errors() {
        let net = RewardNet::new(2, &[4], 0.9, 0, None).expect("valid");
        assert!(net.reward(&array![[1.0f32, 2.0, 3.0]].view()).is_err());
        assert!(net.reward(&array![[f32::NAN, 2.0]].view()).is_err());
        let obs = array![[0.1f32, 0.2]];
        assert!(net.shaped(&obs.view(), &obs.view(), &array![0.0f32, 1.0].view()).is_err());
        assert!(RewardNet::new(2, &[], 0.9, 0, None).is_err());
        assert!(RewardNet::new(2, &[3], 1.5, 0, None).is_err());
    }
}
