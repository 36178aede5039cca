//! One alternating round of Algorithm 1: `n_disc` discriminator steps, then `n_shape` shaping steps.

use std::collections::BTreeMap;

use ndarray::{concatenate, ArrayView2, Axis};

use crate::airl::{discriminator_loss, Batch, DiscMetrics};
use crate::error::Result;
use crate::nn::Adam;
use crate::reward::{NetParams, RewardNet};
use crate::sampler::Sampler;
use crate::shaping::{shaping_loss, Demo, ShapingLosses};
pub use crate::trainer_config::{PhiPairs, ShapeForm, ShapeTarget, TrainerConfig};
use crate::value_err;

/// Adam hyper-parameters and step count together with its moments.
#[derive(Clone, Debug, PartialEq)]
pub struct Optimizer {
    pub adam: Adam,
    pub m: NetParams,
    pub v: NetParams,
}

impl Optimizer {
    fn new(lr: f32, config: &TrainerConfig, like: &NetParams) -> Self {
        let adam = Adam {
            lr,
            beta1: config.adam_betas.0,
            beta2: config.adam_betas.1,
            eps: config.adam_eps,
            weight_decay: config.weight_decay,
            step: 0,
        };
        Optimizer { adam, m: like.zeros_like(), v: like.zeros_like() }
    }

    fn step(&mut self, params: &mut NetParams, grads: &NetParams) {
        self.adam.update(params.slices_mut(), grads.slices(), self.m.slices_mut(), self.v.slices_mut());
    }
}

pub type Metrics = BTreeMap<&'static str, f64>;

/// The reward net with its optimisers, annotated demos and RNG.
#[derive(Clone, Debug)]
pub struct Trainer {
    pub config: TrainerConfig,
    pub net: RewardNet,
    pub disc_opt: Optimizer,
    pub shape_opt: Optimizer,
    pub sampler: Sampler,
    /// Annotated demos: the dataset's first, then `online` ones (policy rollouts annotated during training).
    pub demos: Vec<Demo>,
    pub online: Vec<Demo>,
    pub n_rounds: u64,
}

impl Trainer {
    pub fn new(obs_dim: usize, config: TrainerConfig, obs_keys: Option<Vec<String>>) -> Result<Self> {
        config.validate()?;
        let net = RewardNet::new(obs_dim, &config.hidden, config.gamma, config.seed, obs_keys)?
            .with_level_weight(config.level_weight)?;
        let disc_opt = Optimizer::new(config.disc_lr, &config, &net.params);
        let shape_opt = Optimizer::new(config.shape_lr, &config, &net.params);
        let sampler = Sampler::new(config.seed);
        Ok(Trainer { config, net, disc_opt, shape_opt, sampler, demos: Vec::new(), online: Vec::new(), n_rounds: 0 })
    }

    /// Add annotated demos; `online` ones (annotated policy rollouts) fill at most half of each sampled
    /// shaping step, so however many are added the dataset's demos keep their weight.
    pub fn add_demos(&mut self, demos: Vec<Demo>, online: bool) -> Result<()> {
        if let Some(d) = demos.iter().find(|d| d.states.ncols() != self.net.obs_dim) {
            return Err(crate::shape_err!(
                "annotated demo states have width {} but the trainer's obs_dim is {}",
                d.states.ncols(),
                self.net.obs_dim
            ));
        }
        if online { &mut self.online } else { &mut self.demos }.extend(demos);
        Ok(())
    }

    /// Anchors the net's `f_neg_top` threshold at `level_from` (see [`crate::reward::LevelThreshold`]).
    pub fn set_level_anchors(&mut self, start: &ArrayView2<f32>, end: &ArrayView2<f32>) -> Result<()> {
        self.net.set_level_anchors(start, end, self.config.level_from)
    }

    /// All annotated demos: the dataset's, then the online ones.
    pub fn n_annotated(&self) -> usize {
        self.demos.len() + self.online.len()
    }

    /// `demos_per_step` demo indices (into dataset then online demos): half from each kind (the dataset's
    /// get the odd one), topped up from the other kind when one has too few.
    pub fn sample_demos(&mut self) -> Vec<usize> {
        self.sampler.demos(self.demos.len(), self.online.len(), self.config.demos_per_step)
    }

    fn check_batches(&self, expert: &Batch, policy: &Batch) -> Result<()> {
        for (name, b) in [("expert", expert), ("policy", policy)] {
            if b.obs_dim() != self.net.obs_dim {
                return Err(crate::shape_err!(
                    "{name} transitions have obs width {} but the trainer's obs_dim is {}",
                    b.obs_dim(),
                    self.net.obs_dim
                ));
            }
        }
        Ok(())
    }

    /// Loss and gradient of the discriminator on exactly this batch; nothing changes.
    pub fn discriminator_gradients(&self, expert: &Batch, policy: &Batch) -> Result<(DiscMetrics, NetParams)> {
        self.check_batches(expert, policy)?;
        let mut grads = self.net.params.zeros_like();
        let c = &self.config;
        let metrics = discriminator_loss(&self.net, expert, policy, c.disc_settings(), Some(&mut grads))?;
        Ok((metrics, grads))
    }

    /// Normaliser update with all four observation sets, then one Adam step on this batch.
    pub fn discriminator_step(&mut self, expert: &Batch, policy: &Batch) -> Result<DiscMetrics> {
        self.check_batches(expert, policy)?;
        if self.config.normalize_obs {
            let all = concatenate![Axis(0), expert.obs, expert.next_obs, policy.obs, policy.next_obs];
            self.net.norm.update(&all.view());
        }
        let (metrics, grads) = self.discriminator_gradients(expert, policy)?;
        self.disc_opt.step(&mut self.net.params, &grads);
        Ok(metrics)
    }

    fn demos_at(&self, indices: &[usize]) -> Result<Vec<&Demo>> {
        if self.n_annotated() == 0 {
            return Err(value_err!("no annotated demos: call add_annotated_demos first"));
        }
        indices
            .iter()
            .map(|&i| {
                let demo = match i.checked_sub(self.demos.len()) {
                    None => self.demos.get(i),
                    Some(j) => self.online.get(j),
                };
                demo.ok_or_else(|| {
                    value_err!("demo index {i} out of range (the trainer holds {} annotated demos)", self.n_annotated())
                })
            })
            .collect()
    }

    /// Loss and gradient of the weighted shaping loss over the given demos; nothing changes.
    pub fn shaping_gradients(&self, indices: &[usize]) -> Result<(ShapingLosses, NetParams)> {
        let demos = self.demos_at(indices)?;
        let mut grads = self.net.params.zeros_like();
        let losses = shaping_loss(&self.net, &demos, &self.config, Some(&mut grads))?;
        Ok((losses, grads))
    }

    /// One Adam step of the shaping loss; `None` samples `demos_per_step` demos.
    pub fn shaping_step(&mut self, indices: Option<&[usize]>) -> Result<ShapingLosses> {
        let sampled;
        let indices = match indices {
            Some(i) => i,
            None => {
                sampled = self.sample_demos(); // empty without demos: `demos_at` names the error
                &sampled
            }
        };
        let (losses, mut grads) = self.shaping_gradients(indices)?;
        if self.config.potential_decay > 0.0 {
            grads.potential.add_scaled(self.config.potential_decay, &self.net.params.potential);
        }
        self.shape_opt.step(&mut self.net.params, &grads);
        Ok(losses)
    }

    /// Rows of one discriminator minibatch of a set of `n` transitions; None when the step uses the whole
    /// set (`disc_batch_size` 0 or at least `n`).
    pub fn minibatch_indices(&mut self, n: usize) -> Option<Vec<usize>> {
        self.sampler.minibatch(n, self.config.disc_batch_size)
    }

    fn minibatch(&mut self, batch: &Batch) -> Batch {
        match self.minibatch_indices(batch.len()) {
            Some(idx) => batch.select(&idx),
            None => batch.clone(),
        }
    }

    /// Fits the net to progress alone before training: the normaliser absorbs the annotated span of every
    /// demo (when `normalize_obs`), then `n_steps` shaping steps run. Returns the mean of each loss.
    pub fn warm_up(&mut self, n_steps: usize) -> Result<Metrics> {
        if self.n_annotated() == 0 {
            return Err(value_err!("warm-up needs annotated demos: none were added"));
        }
        if self.config.normalize_obs {
            let spans: Vec<_> = self.demos.iter().chain(&self.online).map(Demo::annotated_span).collect();
            let all = concatenate(Axis(0), &spans).map_err(|e| crate::shape_err!("{e}"))?;
            self.net.norm.update(&all.view());
        }
        let mut metrics = Metrics::new();
        self.shaping_steps(n_steps, &mut metrics)?;
        Ok(metrics)
    }

    /// `n` sampled shaping steps; adds the mean of each loss to `metrics`.
    fn shaping_steps(&mut self, n: usize, metrics: &mut Metrics) -> Result<()> {
        for _ in 0..n {
            let l = self.shaping_step(None)?;
            add_shaping_metrics(metrics, &l, 1.0 / n as f64);
        }
        Ok(())
    }

    /// `n_disc` discriminator steps on minibatches, then `n_shape` shaping steps (when any shaping weight
    /// is non-zero). Returns the mean of every metric over the steps.
    pub fn train_round(&mut self, expert: &Batch, policy: &Batch) -> Result<Metrics> {
        self.check_batches(expert, policy)?;
        let shaping = self.config.shaping_enabled() && self.config.n_shape > 0;
        if shaping && self.n_annotated() == 0 {
            return Err(value_err!("shaping weights are non-zero but no annotated demos were added"));
        }
        let mut metrics = Metrics::new();
        let n_disc = self.config.n_disc;
        for _ in 0..n_disc {
            let (e, p) = (self.minibatch(expert), self.minibatch(policy));
            let m = self.discriminator_step(&e, &p)?;
            add_disc_metrics(&mut metrics, &m, 1.0 / n_disc as f64);
        }
        let n_shape = if shaping { self.config.n_shape } else { 0 };
        self.shaping_steps(n_shape, &mut metrics)?;
        metrics.insert("n_disc_steps", n_disc as f64);
        metrics.insert("n_shape_steps", n_shape as f64);
        self.n_rounds += 1;
        Ok(metrics)
    }
}

pub fn add_disc_metrics(metrics: &mut Metrics, m: &DiscMetrics, weight: f64) {
    *metrics.entry("disc_loss").or_default() += weight * m.loss;
    *metrics.entry("disc_acc_expert").or_default() += weight * m.acc_expert;
    *metrics.entry("disc_acc_policy").or_default() += weight * m.acc_policy;
    if let Some(sq) = m.grad_sq {
        *metrics.entry("disc_grad_sq").or_default() += weight * sq;
    }
}

pub fn add_shaping_metrics(metrics: &mut Metrics, l: &ShapingLosses, weight: f64) {
    *metrics.entry("loss_r").or_default() += weight * l.r;
    *metrics.entry("loss_rr").or_default() += weight * l.rr;
    *metrics.entry("loss_phi").or_default() += weight * l.phi;
    *metrics.entry("loss_rank").or_default() += weight * l.rank;
    *metrics.entry("loss_shape").or_default() += weight * l.total;
}

#[cfg(test)]
pub mod tests {
    use super::*;
    use crate::nn::Mlp;
    use crate::test_util::{random_batch, random_states};
    use rand::seq::index;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use serde_json::{json, Value};

    pub fn test_config() -> TrainerConfig {
        TrainerConfig {
            hidden: vec![16, 16],
            gamma: 0.99,
            level_weight: 0.1,
            level_from: 0.8,
            seed: 7,
            normalize_obs: true,
            disc_lr: 1e-3,
            shape_lr: 1e-3,
            adam_betas: (0.9, 0.999),
            adam_eps: 1e-8,
            weight_decay: 0.0,
            potential_decay: 0.0,
            disc_trains_potential: true,
            disc_sees_potential: true,
            n_disc: 2,
            n_shape: 2,
            disc_batch_size: 8,
            label_smoothing: 0.0,
            grad_penalty: 0.0,
            demos_per_step: 2,
            w_r: 1.0,
            w_rr: 1.0,
            w_phi: 1.0,
            w_rank: 1.0,
            progress_scale: 10.0,
            potential_scale: 1.0,
            success_threshold: 90.0,
            rank_margin: 0.0,
            phi_pairs: PhiPairs::Demo,
            shape_target: ShapeTarget::G,
            shape_form: ShapeForm::Bce,
        }
    }

    pub fn trainer_with_demos(seed: u64) -> Trainer {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut t = Trainer::new(3, test_config(), None).expect("valid");
        let demos = (0..4)
            .map(|i| {
                let p = if i % 2 == 0 { vec![0.0, 50.0, 100.0] } else { vec![0.0, 30.0, 40.0] };
                Demo::new(random_states(11, 3, &mut rng), vec![0, 5, 10], p).expect("valid")
            })
            .collect();
        t.add_demos(demos, false).expect("valid");
        t
    }

    /// The config as JSON with one field replaced (`Value::Null` removes it).
    fn config_json_with(field: &str, value: Value) -> String {
        let mut json: Value = serde_json::from_str(&test_config().to_json().expect("ok")).expect("json");
        let map = json.as_object_mut().expect("an object");
        match value {
            Value::Null => map.remove(field),
            v => map.insert(field.into(), v),
        };
        json.to_string()
    }

    fn config_error(text: &str) -> String {
        match TrainerConfig::from_json(text) {
            Err(e @ crate::error::CoreError::Config(_)) => e.to_string(),
            other => panic!("expected a config error, got {other:?}"),
        }
    }

    #[test]
    fn config_round_trips_through_json_with_shortest_decimals() {
        let c = test_config();
        let text = c.to_json().expect("ok");
        assert_eq!(TrainerConfig::from_json(&text).expect("valid"), c);
        assert!(text.contains("\"gamma\":0.99,") && text.contains("[0.9,0.999]"), "{text}");
        assert!(!text.contains("0.99000"), "{text}");
    }

    #[test]
    fn config_written_by_the_hand_written_writer_still_loads() {
        // `trainer_config` metadata of a trainer file saved before the config was derived with serde (keys
        // sorted), and before `phi_pairs` existed (such files load with pairs within a demo). A field
        // added later without a file default makes this fail ("missing field"): files saved before it lack it.
        let old = r#"{"adam_betas":[0.9,0.999],"adam_eps":1e-8,"demos_per_step":2,"disc_batch_size":8,"disc_lr":0.001,"gamma":0.99,"hidden":[16,16],"label_smoothing":0.0,"n_disc":2,"n_shape":2,"normalize_obs":true,"progress_scale":10.0,"rank_margin":0.0,"seed":7,"shape_lr":0.001,"success_threshold":90.0,"w_phi":1.0,"w_r":1.0,"w_rank":1.0,"w_rr":1.0,"weight_decay":0.0}"#;
        assert_eq!(TrainerConfig::from_json(old).expect("valid"), test_config());
    }

    #[test]
    fn config_errors_name_the_field() {
        let unknown = config_error(&config_json_with("surprise", json!(1)));
        assert!(unknown.contains("unknown field `surprise`"), "{unknown}");
        let missing = config_error(&config_json_with("rank_margin", Value::Null));
        assert!(missing.contains("missing field `rank_margin`"), "{missing}");
        for (field, value, named) in [
            ("disc_lr", json!("fast"), "disc_lr"),
            ("n_disc", json!(1.5), "n_disc"),
            ("seed", json!(-1), "seed"),
            ("normalize_obs", json!(1), "normalize_obs"),
            ("hidden", json!([16, "x"]), "hidden[1]"),
            ("adam_betas", json!([0.9]), "adam_betas"),
            ("shape_form", json!("rank"), "shape_form"),
            ("phi_pairs", json!("some"), "phi_pairs"),
            ("disc_trains_potential", json!("no"), "disc_trains_potential"),
        ] {
            let message = config_error(&config_json_with(field, value));
            assert!(message.contains(&format!("field '{named}'")), "{message}");
        }
        // Out-of-range values are refused by `validate`, by name.
        assert!(config_error(&config_json_with("disc_lr", json!(-1.0))).contains("disc_lr"));
        assert!(config_error(&config_json_with("success_threshold", json!(101.0))).contains("success_threshold"));
        assert!(config_error(&config_json_with("grad_penalty", json!(-0.5))).contains("grad_penalty"));
        assert!(config_error("{").contains("not valid JSON"));
        assert!(config_error(&format!("{} x", test_config().to_json().expect("ok"))).contains("trailing"));
        assert!(config_error("[1, 2]").contains("must be a JSON object"));
    }

    #[test]
    fn training_lowers_the_discriminator_loss() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut t = trainer_with_demos(2);
        let expert = random_batch(64, 3, &mut rng);
        let mut policy = random_batch(64, 3, &mut rng);
        policy.obs += 1.5;
        let first = t.train_round(&expert, &policy).expect("ok")["disc_loss"];
        let mut last = first;
        for _ in 0..100 {
            last = t.train_round(&expert, &policy).expect("ok")["disc_loss"];
        }
        assert!(last < 0.5 * first, "{first} -> {last}");
        assert_eq!(t.n_rounds, 101);
    }

    #[test]
    fn shaping_steps_lower_the_shaping_loss() {
        let mut t = trainer_with_demos(3);
        let all = [0, 1, 2, 3];
        let first = t.shaping_gradients(&all).expect("ok").0.total;
        for _ in 0..200 {
            t.shaping_step(Some(&all)).expect("ok");
        }
        let last = t.shaping_gradients(&all).expect("ok").0.total;
        assert!(last < 0.7 * first, "{first} -> {last}");
    }

    #[test]
    fn potential_decay_shrinks_h_in_shaping_steps_and_leaves_g_alone() {
        let norm = |m: &Mlp| m.tensors().iter().flat_map(|(_, _, d)| d.iter()).map(|x| x * x).sum::<f32>();
        let mut plain = trainer_with_demos(3);
        let mut decayed = trainer_with_demos(3);
        decayed.config.potential_decay = 0.5;
        for _ in 0..100 {
            plain.shaping_step(Some(&[0, 1, 2, 3])).expect("ok");
            decayed.shaping_step(Some(&[0, 1, 2, 3])).expect("ok");
        }
        assert_eq!(plain.net.params.reward, decayed.net.params.reward, "g's shaping gradient does not see h");
        let (p, d) = (norm(&plain.net.params.potential), norm(&decayed.net.params.potential));
        assert!(d < 0.8 * p, "|h|^2 {p} -> {d}");
    }

    #[test]
    fn warm_up_absorbs_the_demos_into_the_normaliser_and_lowers_the_shaping_loss() {
        let mut t = trainer_with_demos(5);
        let before = t.shaping_gradients(&[0, 1]).expect("ok").0.total;
        let m = t.warm_up(40).expect("ok");
        assert!(m["loss_shape"].is_finite());
        assert!(t.net.norm.count > 0.0, "the normaliser saw the demos");
        let after = t.shaping_gradients(&[0, 1]).expect("ok").0.total;
        assert!(after < before, "{after} >= {before}");
        assert_eq!(t.n_rounds, 0, "a warm-up is not a round");
        let mut empty = Trainer::new(3, test_config(), None).expect("valid");
        assert!(empty.warm_up(1).is_err());
    }

    #[test]
    fn a_discriminator_that_does_not_train_the_potential_leaves_h_to_the_shaping() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut t = trainer_with_demos(4);
        t.config.disc_trains_potential = false;
        let (e, p) = (random_batch(20, 3, &mut rng), random_batch(16, 3, &mut rng));
        let (_, grads) = t.discriminator_gradients(&e, &p).expect("ok");
        assert_eq!(grads.potential, t.net.params.potential.zeros_like());
        assert_ne!(grads.reward, t.net.params.reward.zeros_like());
        let h_before = t.net.params.potential.clone();
        t.discriminator_step(&e, &p).expect("ok");
        assert_eq!(t.net.params.potential, h_before);
        t.shaping_step(None).expect("ok");
        assert_ne!(t.net.params.potential, h_before, "the shaping still trains h");
    }

    #[test]
    fn a_discriminator_that_does_not_see_the_potential_ignores_h() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let mut t = trainer_with_demos(4);
        (t.config.disc_trains_potential, t.config.disc_sees_potential) = (false, false);
        let (e, p) = (random_batch(20, 3, &mut rng), random_batch(16, 3, &mut rng));
        let (before, grads) = t.discriminator_gradients(&e, &p).expect("ok");
        assert_eq!(grads.potential, t.net.params.potential.zeros_like());
        for w in t.net.params.potential.slices_mut() {
            w.fill(3.0);
        }
        assert_eq!(t.discriminator_gradients(&e, &p).expect("ok").0, before, "h does not change the loss");
        t.config.disc_sees_potential = true;
        assert_ne!(t.discriminator_gradients(&e, &p).expect("ok").0, before, "h is in the logit again");
    }

    #[test]
    fn training_a_potential_the_discriminator_does_not_see_is_refused() {
        let mut config = test_config();
        config.disc_sees_potential = false;
        let message = Trainer::new(3, config, None).expect_err("refused").to_string();
        assert!(message.contains("disc_trains_potential needs disc_sees_potential"), "{message}");
    }

    #[test]
    fn airl_rounds_skip_shaping_and_need_no_demos() {
        let mut config = test_config();
        config.w_r = 0.0;
        config.w_rr = 0.0;
        config.w_phi = 0.0;
        config.w_rank = 0.0;
        let mut t = Trainer::new(3, config, None).expect("valid");
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let b = random_batch(10, 3, &mut rng);
        let m = t.train_round(&b, &b).expect("ok");
        assert_eq!(m["n_shape_steps"], 0.0);
        assert!(!m.contains_key("loss_r"));
        // With shaping on and no demos, the round refuses.
        let mut t = Trainer::new(3, test_config(), None).expect("valid");
        assert!(t.train_round(&b, &b).is_err());
        assert!(t.shaping_step(None).is_err());
        let mut t = trainer_with_demos(5);
        assert!(t.shaping_step(Some(&[9])).is_err());
    }

    #[test]
    fn online_demos_fill_at_most_half_of_each_shaping_step() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut t = trainer_with_demos(7); // 4 dataset demos
        t.config.demos_per_step = 4;
        // without online demos the sampling is what it always was
        let mut rng_copy = t.sampler.rng.clone();
        assert_eq!(t.clone().sample_demos(), index::sample(&mut rng_copy, 4, 4).into_vec());
        let online = (0..10)
            .map(|_| Demo::new(random_states(11, 3, &mut rng), vec![0, 10], vec![0.0, 5.0]).expect("valid"))
            .collect();
        t.add_demos(online, true).expect("valid");
        assert_eq!(t.n_annotated(), 14);
        for _ in 0..50 {
            let idx = t.sample_demos();
            assert_eq!(idx.len(), 4);
            assert_eq!(idx.iter().filter(|&&i| i < 4).count(), 2, "{idx:?}");
            assert!(idx.iter().all(|&i| i < 14));
        }
        t.config.demos_per_step = 16; // more than there are: every demo once
        let mut all = t.sample_demos();
        all.sort_unstable();
        assert_eq!(all, (0..14).collect::<Vec<_>>());
        t.config.demos_per_step = 8; // one dataset demo and many online: the online ones top it up
        t.demos.truncate(1);
        assert_eq!(t.sample_demos().iter().filter(|&&i| i < 1).count(), 1);
        assert!(t.shaping_step(Some(&[0, 1, 10])).is_ok() && t.shaping_step(Some(&[11])).is_err());
    }

    #[test]
    fn normaliser_sees_every_discriminator_observation() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let mut t = trainer_with_demos(6);
        let e = random_batch(5, 3, &mut rng);
        let p = random_batch(7, 3, &mut rng);
        t.discriminator_step(&e, &p).expect("ok");
        assert_eq!(t.net.norm.count, 24.0);
        t.shaping_step(None).expect("ok");
        assert_eq!(t.net.norm.count, 24.0);
    }
}
