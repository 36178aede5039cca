//! The AIRL discriminator (eq. 2-3): `logit = f(s, a, s') − log π(a|s)`, binary cross-entropy with
//! label 1 for demonstration transitions and 0 for policy transitions. With the potential left out of
//! the logit ([`Potential::Absent`]) it is `g(s) − log π(a|s)`. An optional gradient penalty (as in
//! Discriminator-Actor-Critic, zero-centred) keeps the trained part of the logit smooth in the states.

use ndarray::{concatenate, s, Array1, Array2, Axis};

use crate::error::Result;
use crate::nn::MlpCache;
use crate::reward::{check_finite, check_same_len, NetParams, RewardNet};
use crate::{shape_err, value_err};

/// A validated batch of transitions with the policy's log-likelihood of each action.
#[derive(Clone, Debug)]
pub struct Batch {
    pub obs: Array2<f32>,
    pub next_obs: Array2<f32>,
    pub terminated: Array1<f32>,
    pub log_pi: Array1<f32>,
}

impl Batch {
    pub fn new(obs: Array2<f32>, next_obs: Array2<f32>, terminated: Array1<f32>, log_pi: Array1<f32>) -> Result<Self> {
        let n = obs.nrows();
        if n == 0 {
            return Err(value_err!("empty batch: obs has no rows"));
        }
        if next_obs.ncols() != obs.ncols() {
            return Err(shape_err!("next_obs has width {} but obs has width {}", next_obs.ncols(), obs.ncols()));
        }
        check_same_len(
            n,
            &[("next_obs", next_obs.nrows()), ("terminated", terminated.len()), ("log_pi", log_pi.len())],
        )?;
        check_finite("obs", obs.iter())?;
        check_finite("next_obs", next_obs.iter())?;
        check_finite("log_pi", log_pi.iter())?;
        if let Some(bad) = terminated.iter().find(|&&d| d != 0.0 && d != 1.0) {
            return Err(value_err!("terminated must be 0 or 1 (or bool), found {bad}"));
        }
        Ok(Batch { obs, next_obs, terminated, log_pi })
    }

    pub fn len(&self) -> usize {
        self.obs.nrows()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn obs_dim(&self) -> usize {
        self.obs.ncols()
    }

    /// The rows at `indices`.
    pub fn select(&self, indices: &[usize]) -> Batch {
        Batch {
            obs: self.obs.select(Axis(0), indices),
            next_obs: self.next_obs.select(Axis(0), indices),
            terminated: self.terminated.select(Axis(0), indices),
            log_pi: self.log_pi.select(Axis(0), indices),
        }
    }
}

/// Loss and accuracies of one discriminator evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DiscMetrics {
    pub loss: f64,
    /// Share of demonstration logits > 0.
    pub acc_expert: f64,
    /// Share of policy logits < 0.
    pub acc_policy: f64,
    /// Mean squared norm of the penalised input gradient (only with a gradient penalty).
    pub grad_sq: Option<f64>,
}

/// `softplus(x) − t·x`: binary cross-entropy of logit `x` against the soft target `t`.
pub fn bce_with_logits(target: f32, x: f32) -> f64 {
    let x = x as f64;
    x.max(0.0) + (-x.abs()).exp().ln_1p() - target as f64 * x
}

pub fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// How the potential `h` takes part in the discriminator (`disc_sees_potential`, `disc_trains_potential`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Potential {
    /// In the logit (`f = g + γh' − h`) and trained by it: AIRL's.
    Trained,
    /// In the logit, but no gradient reaches it (`h` is trained by progress alone).
    Fixed,
    /// Not in the logit (`g − log π`): `h` is a shaping of the policy's reward only.
    Absent,
}

/// The settings of the discriminator loss (from `TrainerConfig`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DiscSettings {
    /// `ε`: targets `1 − ε/2` and `ε/2`.
    pub label_smoothing: f32,
    pub potential: Potential,
    /// `λ` of the gradient penalty (0: none).
    pub grad_penalty: f32,
}

/// Discriminator loss `½·mean_demo BCE(1 − ε/2, logit) + ½·mean_policy BCE(ε/2, logit)` (balanced even
/// when the halves differ in size), plus `λ·mean ‖∇ logit‖²` over every row when `grad_penalty` is set:
/// the gradient of the part of the logit the discriminator trains, with respect to the normalised states
/// (`g(ŝ) − h(ŝ)` and `γ(1 − d)·h(ŝ')` with [`Potential::Trained`], else `g(ŝ)`). Adds its gradient to
/// `grads` when given.
pub fn discriminator_loss(
    net: &RewardNet,
    expert: &Batch,
    policy: &Batch,
    settings: DiscSettings,
    mut grads: Option<&mut NetParams>,
) -> Result<DiscMetrics> {
    let DiscSettings { label_smoothing, potential, grad_penalty } = settings;
    for (name, batch) in [("expert", expert), ("policy", policy)] {
        if batch.obs_dim() != net.obs_dim {
            return Err(shape_err!(
                "{name} transitions have obs width {} but the net expects {}",
                batch.obs_dim(),
                net.obs_dim
            ));
        }
    }
    let (n_e, n_p) = (expert.len(), policy.len());
    let n = n_e + n_p;
    let obs = net.normalize(&concatenate![Axis(0), expert.obs, policy.obs].view());
    let next_obs = net.normalize(&concatenate![Axis(0), expert.next_obs, policy.next_obs].view());
    let terminated = concatenate![Axis(0), expert.terminated, policy.terminated];
    let log_pi = concatenate![Axis(0), expert.log_pi, policy.log_pi];

    let seen = (potential != Potential::Absent)
        .then(|| net.params.potential.forward_train(concatenate![Axis(0), obs, next_obs]));
    let (g, g_cache) = net.params.reward.forward_train(obs);
    let gamma = net.gamma;

    let (mut loss, mut correct_e, mut correct_p) = (0.0f64, 0usize, 0usize);
    let mut d_logit = Array1::<f32>::zeros(n);
    for i in 0..n {
        let shaping = seen.as_ref().map_or(0.0, |(h, _)| gamma * (1.0 - terminated[i]) * h[n + i] - h[i]);
        let logit = g[i] + shaping - log_pi[i];
        let (target, weight) = if i < n_e {
            correct_e += usize::from(logit > 0.0);
            (1.0 - 0.5 * label_smoothing, 0.5 / n_e as f32)
        } else {
            correct_p += usize::from(logit < 0.0);
            (0.5 * label_smoothing, 0.5 / n_p as f32)
        };
        loss += weight as f64 * bce_with_logits(target, logit);
        d_logit[i] = weight * (sigmoid(logit) - target);
    }

    let trained_h = match (potential, &seen) {
        (Potential::Trained, Some((_, h_cache))) => Some(h_cache),
        _ => None,
    };
    let grad_sq = (grad_penalty > 0.0).then(|| {
        let discount = terminated.mapv(|d| gamma * (1.0 - d));
        let parts = PenaltyParts { net, g_cache: &g_cache, h_cache: trained_h, discount: &discount };
        gradient_penalty(parts, grad_penalty, grads.as_deref_mut())
    });
    if let Some(grads) = grads {
        net.params.reward.backward(&g_cache, &d_logit.view(), &mut grads.reward);
        if let Some(h_cache) = trained_h {
            let mut d_h = Array1::<f32>::zeros(2 * n);
            for i in 0..n {
                d_h[i] = -d_logit[i];
                d_h[n + i] = gamma * (1.0 - terminated[i]) * d_logit[i];
            }
            net.params.potential.backward(h_cache, &d_h.view(), &mut grads.potential);
        }
    }
    Ok(DiscMetrics {
        loss: loss + grad_sq.map_or(0.0, |sq| grad_penalty as f64 * sq),
        acc_expert: correct_e as f64 / n_e as f64,
        acc_policy: correct_p as f64 / n_p as f64,
        grad_sq,
    })
}

/// The forward passes a gradient penalty differentiates: `g` on the `n` states, and, when the
/// discriminator trains it, `h` on the states then the next states (`2n` rows), with `γ(1 − d)` per row.
struct PenaltyParts<'a> {
    net: &'a RewardNet,
    g_cache: &'a MlpCache,
    h_cache: Option<&'a MlpCache>,
    discount: &'a Array1<f32>,
}

/// `mean ‖∇ logit‖²` over the rows (see [`discriminator_loss`]); adds `λ` times its gradient to `grads`.
fn gradient_penalty(parts: PenaltyParts, lambda: f32, grads: Option<&mut NetParams>) -> f64 {
    let PenaltyParts { net, g_cache, h_cache, discount } = parts;
    let (v_g, g_inputs) = net.params.reward.input_gradient(g_cache);
    let n = v_g.nrows();
    let potential = h_cache.map(|cache| net.params.potential.input_gradient(cache));
    // ∇_ŝ logit and ∇_ŝ' logit (the latter only when h is trained).
    let (d_s, d_next) = match &potential {
        Some((v_h, _)) => {
            let next = &v_h.slice(s![n.., ..]) * &discount.view().insert_axis(Axis(1));
            (&v_g - &v_h.slice(s![..n, ..]), Some(next))
        }
        None => (v_g, None),
    };
    let sq = d_s.iter().chain(d_next.iter().flatten()).map(|&v| (v as f64) * (v as f64)).sum::<f64>() / n as f64;
    if let Some(grads) = grads {
        let scale = 2.0 * lambda / n as f32;
        net.params.reward.input_gradient_backward(&g_inputs, &(&d_s * scale).view(), &mut grads.reward);
        if let (Some((_, h_inputs)), Some(next)) = (&potential, &d_next) {
            let weighted_next = next * &discount.view().insert_axis(Axis(1));
            let d_v_h = concatenate![Axis(0), &d_s * -scale, weighted_next * scale];
            net.params.potential.input_gradient_backward(h_inputs, &d_v_h.view(), &mut grads.potential);
        }
    }
    sq
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::{assert_gradients_match_finite_differences, random_batch};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn settings(label_smoothing: f32, potential: Potential, grad_penalty: f32) -> DiscSettings {
        DiscSettings { label_smoothing, potential, grad_penalty }
    }

    /// The loss's gradient against central differences, with `h` trained and absent from the logit.
    /// (With `Fixed`, the loss depends on `h` but no gradient reaches it, by design.)
    fn check_gradient(seed: u64, n_expert: usize, n_policy: usize, grad_penalty: f32) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut net = RewardNet::new(4, &[6, 5], 0.9, 1, None).expect("valid");
        net.norm.update(&random_batch(20, 4, &mut rng).obs.view());
        let expert = random_batch(n_expert, 4, &mut rng);
        let policy = random_batch(n_policy, 4, &mut rng);
        for potential in [Potential::Trained, Potential::Absent] {
            let settings = settings(0.2, potential, grad_penalty);
            assert_gradients_match_finite_differences(&mut net, |net, grads| {
                discriminator_loss(net, &expert, &policy, settings, grads).expect("valid").loss
            });
        }
    }

    #[test]
    fn gradient_matches_finite_differences() {
        check_gradient(11, 7, 5, 0.0);
    }

    #[test]
    fn gradient_penalty_gradient_matches_finite_differences() {
        check_gradient(13, 3, 2, 3.0);
    }

    #[test]
    fn gradient_penalty_adds_lambda_times_the_squared_slope() {
        // g(ŝ) = relu(w·ŝ + 100) = w·ŝ + 100 on these states: ∇g = w for every row; h = 0.
        let mut rng = ChaCha8Rng::seed_from_u64(14);
        let mut net = RewardNet::new(3, &[1], 0.9, 0, None).expect("valid");
        net.params.reward.fill(0.0);
        net.params.potential.fill(0.0);
        let g = &mut net.params.reward.layers;
        g[0].weight.assign(&ndarray::arr2(&[[1.0, -2.0, 2.0]]));
        g[0].bias.fill(100.0);
        g[1].weight.fill(1.0);
        let (expert, policy) = (random_batch(4, 3, &mut rng), random_batch(5, 3, &mut rng));
        let plain =
            discriminator_loss(&net, &expert, &policy, settings(0.0, Potential::Absent, 0.0), None).expect("ok");
        let with = discriminator_loss(&net, &expert, &policy, settings(0.0, Potential::Absent, 0.5), None).expect("ok");
        assert_eq!(plain.grad_sq, None);
        assert!((with.grad_sq.expect("penalised") - 9.0).abs() < 1e-5);
        assert!((with.loss - plain.loss - 4.5).abs() < 1e-5);
        // With h trained: ∇ŝ(g − h) and γ(1 − d)∇ŝ'h; here h = 0 on every state, so only g's slope counts.
        let trained = settings(0.0, Potential::Trained, 0.5);
        let m = discriminator_loss(&net, &expert, &policy, trained, None).expect("ok");
        assert!((m.grad_sq.expect("penalised") - 9.0).abs() < 1e-5);
    }

    #[test]
    fn known_value_for_zero_logits() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let mut net = RewardNet::new(3, &[4], 0.99, 0, None).expect("valid");
        for s in net.params.slices_mut() {
            s.fill(0.0);
        }
        let mut expert = random_batch(4, 3, &mut rng);
        expert.log_pi.fill(0.0);
        let mut policy = random_batch(6, 3, &mut rng);
        policy.log_pi.fill(0.0);
        let m =
            discriminator_loss(&net, &expert, &policy, settings(0.0, Potential::Trained, 0.0), None).expect("valid");
        assert!((m.loss - std::f64::consts::LN_2).abs() < 1e-6);
        assert_eq!((m.acc_expert, m.acc_policy), (0.0, 0.0));
        // log π = +1 on policy and −1 on demos: every logit is classified right.
        expert.log_pi.fill(-1.0);
        policy.log_pi.fill(1.0);
        let m =
            discriminator_loss(&net, &expert, &policy, settings(0.0, Potential::Trained, 0.0), None).expect("valid");
        assert_eq!((m.acc_expert, m.acc_policy), (1.0, 1.0));
        assert!((m.loss - (1.0f64 + (-1.0f64).exp()).ln()).abs() < 1e-6);
    }

    #[test]
    fn invalid_batches_are_rejected() {
        let obs = Array2::<f32>::zeros((3, 2));
        let ok = Batch::new(obs.clone(), obs.clone(), Array1::zeros(3), Array1::zeros(3));
        assert!(ok.is_ok());
        assert!(Batch::new(obs.clone(), obs.clone(), Array1::zeros(2), Array1::zeros(3)).is_err());
        assert!(Batch::new(obs.clone(), Array2::zeros((3, 3)), Array1::zeros(3), Array1::zeros(3)).is_err());
        assert!(Batch::new(obs.clone(), obs.clone(), Array1::from_elem(3, 0.5), Array1::zeros(3)).is_err());
        assert!(Batch::new(obs.clone(), obs.clone(), Array1::zeros(3), Array1::from_elem(3, f32::NAN)).is_err());
        assert!(Batch::new(Array2::zeros((0, 2)), Array2::zeros((0, 2)), Array1::zeros(0), Array1::zeros(0)).is_err());
    }
}
