//! The four progress-shaping losses, eq. 5-8 (see docs/method.md, 'Progress shaping').
//!
//! A demo's states `s_0..s_T` carry progress `p_k` at boundaries `b_0 < … < b_K`. With `p̂ = p/100`,
//! `Δp̂_k = p̂_k − p̂_{k−1}`, segment returns `G_k = Σ_{t=b_{k−1}}^{b_k−1} g(ŝ_t)` and `h_k = h(ŝ_{b_k})`:
//! - `loss_r    = mean_k BCE(σ(κΔp̂_k), G_k)` over every segment of the step's demos;
//! - `loss_rr   = mean BCE(σ(κ(Δp̂_i − Δp̂_j)), G_i − G_j)` over segment pairs i < j of one demo;
//! - `loss_phi  = mean BCE(σ(κ(p̂_j − p̂_i)), (h_j − h_i)/τ)` over boundary pairs i < j of one demo
//!   (`phi_pairs` "demo") or of the whole step (`phi_pairs` "all"), `τ` = `potential_scale`;
//! - `loss_rank = mean_{failed d} max(0, G(d) − min_{successful d'} G(d') + margin)`, 0 unless the step
//!   holds both failed and successful demos (success: final progress ≥ threshold).
//!
//! With `shape_form` "corr", eq. 5 is `1 − ρ(G_k, Δp̂_k)` and eq. 7 `1 − ρ(h_k, p̂_k)`, Pearson's ρ pooled
//! over the step's segments and boundaries: free of `κ` and of the scale of the values.

use std::ops::Range;

use ndarray::{concatenate, s, Array1, Array2, ArrayView2, Axis};

use crate::airl::{bce_with_logits, sigmoid};
use crate::error::Result;
use crate::reward::{check_finite, NetParams, RewardNet};
use crate::trainer_config::{PhiPairs, ShapeForm, ShapeTarget, TrainerConfig};
use crate::{shape_err, value_err};

/// An annotated demo, validated once when handed to the core.
#[derive(Clone, Debug)]
pub struct Demo {
    pub states: Array2<f32>,
    pub boundaries: Vec<usize>,
    /// Progress in [0, 100] at each boundary.
    pub progress: Vec<f32>,
}

impl Demo {
    pub fn new(states: Array2<f32>, boundaries: Vec<i64>, progress: Vec<f32>) -> Result<Self> {
        let n_states = states.nrows();
        if n_states < 2 {
            return Err(value_err!("states must hold at least 2 states (T + 1 with T >= 1), got {n_states}"));
        }
        check_finite("states", states.iter())?;
        if boundaries.len() < 2 {
            return Err(shape_err!("boundaries must hold at least 2 entries (one segment), got {}", boundaries.len()));
        }
        if progress.len() != boundaries.len() {
            return Err(shape_err!(
                "progress has {} entries but boundaries has {}: one progress value per boundary",
                progress.len(),
                boundaries.len()
            ));
        }
        for (k, pair) in boundaries.windows(2).enumerate() {
            if pair[1] <= pair[0] {
                return Err(value_err!(
                    "boundaries must be strictly increasing, but b[{}] = {} >= b[{}] = {}",
                    k,
                    pair[0],
                    k + 1,
                    pair[1]
                ));
            }
        }
        let (first, last) = (boundaries[0], boundaries[boundaries.len() - 1]);
        if first < 0 || last >= n_states as i64 {
            return Err(value_err!(
                "boundaries must lie in [0, {}] (states has {n_states} rows), got {first}..{last}",
                n_states - 1
            ));
        }
        for (k, &p) in progress.iter().enumerate() {
            if !p.is_finite() || !(0.0..=100.0).contains(&p) {
                return Err(value_err!("progress[{k}] = {p} is outside [0, 100]"));
            }
        }
        let boundaries = boundaries.into_iter().map(|b| b as usize).collect();
        Ok(Demo { states, boundaries, progress })
    }

    pub fn n_segments(&self) -> usize {
        self.boundaries.len() - 1
    }

    /// The states from the first boundary to the last, both included.
    pub fn annotated_span(&self) -> ArrayView2<'_, f32> {
        self.states.slice(s![self.boundaries[0]..=self.boundaries[self.n_segments()], ..])
    }

    pub fn final_progress(&self) -> f32 {
        self.progress[self.progress.len() - 1]
    }
}

/// Unweighted loss values and their weighted sum.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ShapingLosses {
    pub r: f64,
    pub rr: f64,
    pub phi: f64,
    pub rank: f64,
    pub total: f64,
}

/// Where one demo sits in the packed vectors: its segments (in `segment_rows`, `gains`, the segment
/// returns) and its boundaries (in `levels`, the `h` rows).
struct DemoSpan {
    segments: Range<usize>,
    boundaries: Range<usize>,
}

/// The demos of one shaping step packed for one forward pass per MLP: the `g` rows (every step of each
/// demo's annotated span) and the `h` rows (every boundary state), each concatenated in demo order, with
/// the annotations flattened alongside.
struct PackedDemos<'a> {
    demos: &'a [&'a Demo],
    spans: Vec<DemoSpan>,
    /// The rows of each segment in the packed `g` input.
    segment_rows: Vec<Range<usize>>,
    /// The demo of each segment.
    segment_demo: Vec<usize>,
    /// `Δp̂_k` of each segment.
    gains: Vec<f32>,
    /// `p̂` at each boundary.
    levels: Vec<f32>,
}

impl<'a> PackedDemos<'a> {
    fn new(net: &RewardNet, demos: &'a [&'a Demo]) -> Result<Self> {
        if demos.is_empty() {
            return Err(value_err!("shaping needs at least one annotated demo"));
        }
        if let Some(d) = demos.iter().find(|d| d.states.ncols() != net.obs_dim) {
            return Err(shape_err!(
                "annotated demo states have width {} but the net expects {}",
                d.states.ncols(),
                net.obs_dim
            ));
        }
        let mut packed = PackedDemos {
            demos,
            spans: Vec::new(),
            segment_rows: Vec::new(),
            segment_demo: Vec::new(),
            gains: Vec::new(),
            levels: Vec::new(),
        };
        let mut row = 0;
        for (index, d) in demos.iter().enumerate() {
            packed.segment_demo.extend(std::iter::repeat_n(index, d.n_segments()));
            let p: Vec<f32> = d.progress.iter().map(|p| p / 100.0).collect();
            let (segments, boundaries) = (packed.gains.len(), packed.levels.len());
            packed.spans.push(DemoSpan {
                segments: segments..segments + d.n_segments(),
                boundaries: boundaries..boundaries + p.len(),
            });
            packed.gains.extend(p.windows(2).map(|w| w[1] - w[0]));
            packed.levels.extend(p);
            for pair in d.boundaries.windows(2) {
                packed.segment_rows.push(row..row + pair[1] - pair[0]);
                row += pair[1] - pair[0];
            }
        }
        Ok(packed)
    }

    /// Normalised input of `g`: the states of every segment, in order.
    fn g_input(&self, net: &RewardNet) -> Result<Array2<f32>> {
        let views: Vec<ArrayView2<f32>> =
            self.demos.iter().map(|d| d.states.slice(s![d.boundaries[0]..d.boundaries[d.n_segments()], ..])).collect();
        Ok(net.normalize(&concatenate(Axis(0), &views).map_err(|e| shape_err!("{e}"))?.view()))
    }

    /// Normalised input of `h`: every boundary state, in order.
    fn h_input(&self, net: &RewardNet) -> Result<Array2<f32>> {
        let rows: Vec<Array2<f32>> = self.demos.iter().map(|d| d.states.select(Axis(0), &d.boundaries)).collect();
        let views: Vec<ArrayView2<f32>> = rows.iter().map(|a| a.view()).collect();
        Ok(net.normalize(&concatenate(Axis(0), &views).map_err(|e| shape_err!("{e}"))?.view()))
    }

    /// Normalised input of `h` for `ShapeTarget::F`: every state of each demo's annotated span, the last
    /// included (demo `d`'s step `t` of the `g` rows sits at row `t + d` here).
    fn span_input(&self, net: &RewardNet) -> Result<Array2<f32>> {
        let views: Vec<ArrayView2<f32>> = self.demos.iter().map(|d| d.annotated_span()).collect();
        Ok(net.normalize(&concatenate(Axis(0), &views).map_err(|e| shape_err!("{e}"))?.view()))
    }

    /// The potential part of each segment's `f` return, `Σ_t γ h(ŝ_{t+1}) − h(ŝ_t)`, from `h` on the spans.
    fn potential_returns(&self, h_span: &Array1<f32>, gamma: f32) -> Vec<f32> {
        let step = |t: usize| gamma * h_span[t + 1] - h_span[t];
        self.segment_rows
            .iter()
            .zip(&self.segment_demo)
            .map(|(rows, &d)| rows.clone().map(|t| step(t + d)).sum())
            .collect()
    }

    /// The gradient with respect to `h` on the spans from the one with respect to the segment returns.
    fn spread_potential(&self, d_returns: &[f32], gamma: f32, n_rows: usize) -> Array1<f32> {
        let mut d_h = Array1::<f32>::zeros(n_rows);
        for ((rows, &d), &dr) in self.segment_rows.iter().zip(&self.segment_demo).zip(d_returns) {
            for t in rows.clone() {
                d_h[t + d + 1] += gamma * dr;
                d_h[t + d] -= dr;
            }
        }
        d_h
    }

    /// Segment returns `G_k = Σ g(ŝ_t)` from the per-state `g`.
    fn segment_returns(&self, g: &Array1<f32>) -> Vec<f32> {
        self.segment_rows.iter().map(|rows| g.slice(s![rows.clone()]).sum()).collect()
    }

    /// The gradient with respect to every `g(ŝ_t)` from the one with respect to the segment returns
    /// (`∂G_k/∂g_t = 1` for every step t of segment k).
    fn spread(&self, d_returns: &[f32]) -> Array1<f32> {
        let n = self.segment_rows.last().map_or(0, |rows| rows.end);
        let mut d_g = Array1::<f32>::zeros(n);
        for (rows, &d) in self.segment_rows.iter().zip(d_returns) {
            d_g.slice_mut(s![rows.clone()]).fill(d);
        }
        d_g
    }

    /// The sum of the segment returns of demo `d`.
    fn demo_return(&self, returns: &[f32], d: usize) -> f32 {
        returns[self.spans[d].segments.clone()].iter().sum()
    }
}

/// Added to both variances of [`corr_loss`], so that values with no spread keep a finite gradient.
pub const CORR_EPS: f64 = 1e-6;

/// `1 − ρ(values, signal)`, Pearson's correlation over all entries, with `CORR_EPS` added to both
/// variances; adds `weight ×` its gradient with respect to `values` to `grad`. 0 (no gradient) when
/// there are fewer than two entries or `signal` has no spread.
fn corr_loss(signal: &[f32], values: &[f32], weight: f32, grad: &mut [f32]) -> f64 {
    let n = values.len() as f64;
    let mean = |v: &[f32]| v.iter().map(|&x| x as f64).sum::<f64>() / n;
    let (ms, mv) = (mean(signal), mean(values));
    let ds: Vec<f64> = signal.iter().map(|&x| x as f64 - ms).collect();
    let dv: Vec<f64> = values.iter().map(|&x| x as f64 - mv).collect();
    let spread = |d: &[f64]| d.iter().map(|x| x * x).sum::<f64>() / n;
    if values.len() < 2 || spread(&ds) == 0.0 {
        return 0.0;
    }
    let (ss, sv) = ((spread(&ds) + CORR_EPS).sqrt(), (spread(&dv) + CORR_EPS).sqrt());
    let rho = ds.iter().zip(&dv).map(|(a, b)| a * b).sum::<f64>() / (n * ss * sv);
    for (k, g) in grad.iter_mut().enumerate() {
        *g -= weight * ((ds[k] / ss - rho * dv[k] / sv) / (n * sv)) as f32;
    }
    1.0 - rho
}

/// Index pairs `(i, j)`, `i < j`, of a range.
fn pairs(range: &Range<usize>) -> impl Iterator<Item = (usize, usize)> + '_ {
    range.clone().flat_map(move |i| (i + 1..range.end).map(move |j| (i, j)))
}

/// Eq. 5, `mean_k BCE(σ(κΔp̂_k), G_k)` over every segment (or `1 − ρ(G_k, Δp̂_k)`); adds `w_r ×` its
/// gradient with respect to the segment returns to `d_returns`.
fn loss_r(packed: &PackedDemos, returns: &[f32], config: &TrainerConfig, d_returns: &mut [f32]) -> f64 {
    let (kappa, weight) = (config.progress_scale, config.w_r);
    if config.shape_form == ShapeForm::Corr {
        return corr_loss(&packed.gains, returns, weight, d_returns);
    }
    let n = returns.len();
    let mut loss = 0.0;
    for (k, (&gain, &x)) in packed.gains.iter().zip(returns).enumerate() {
        let target = sigmoid(kappa * gain);
        loss += bce_with_logits(target, x) / n as f64;
        d_returns[k] += weight * (sigmoid(x) - target) / n as f32;
    }
    loss
}

/// `mean BCE(σ(κ(signal_a − signal_b)), value_a − value_b)` over the ordered pairs `(a, b)`, `n` of them;
/// adds `weight ×` its gradient with respect to `values` to `grad`. Eq. 6 and 7 are this on different pairs.
fn pair_loss(
    ordered: impl Iterator<Item = (usize, usize)>,
    n: usize,
    (signal, values): (&[f32], &[f32]),
    (kappa, weight): (f32, f32),
    grad: &mut [f32],
) -> f64 {
    let mut loss = 0.0;
    for (a, b) in ordered {
        let target = sigmoid(kappa * (signal[a] - signal[b]));
        let x = values[a] - values[b];
        loss += bce_with_logits(target, x) / n as f64;
        let d_x = weight * (sigmoid(x) - target) / n as f32;
        grad[a] += d_x;
        grad[b] -= d_x;
    }
    loss
}

/// Eq. 6, `mean BCE(σ(κ(Δp̂_i − Δp̂_j)), G_i − G_j)` over segment pairs i < j of one demo; adds
/// `weight ×` its gradient with respect to the segment returns to `d_returns`.
fn loss_rr(packed: &PackedDemos, returns: &[f32], kappa: f32, weight: f32, d_returns: &mut [f32]) -> f64 {
    let n: usize = packed.spans.iter().map(|s| s.segments.len() * (s.segments.len() - 1) / 2).sum();
    let ordered = packed.spans.iter().flat_map(|s| pairs(&s.segments));
    pair_loss(ordered, n, (&packed.gains, returns), (kappa, weight), d_returns)
}

/// Eq. 7, `mean BCE(σ(κ(p̂_j − p̂_i)), (h_j − h_i)/τ)` (`τ` = `potential_scale`) over boundary pairs
/// i < j of one demo (or, with `PhiPairs::All`, of every demo of the step; or `1 − ρ(h_k, p̂_k)` over every
/// boundary of the step); adds `w_phi ×` its gradient with respect to the boundary potentials to `d_h`.
fn loss_phi(packed: &PackedDemos, h: &[f32], config: &TrainerConfig, d_h: &mut [f32]) -> f64 {
    if config.shape_form == ShapeForm::Corr {
        return corr_loss(&packed.levels, h, config.w_phi, d_h);
    }
    let spans: Vec<Range<usize>> = match config.phi_pairs {
        PhiPairs::Demo => packed.spans.iter().map(|s| s.boundaries.clone()).collect(),
        PhiPairs::All => std::iter::once(0..packed.levels.len()).collect(),
    };
    let n: usize = spans.iter().map(|s| s.len() * (s.len() - 1) / 2).sum();
    let ordered = spans.iter().flat_map(pairs).map(|(i, j)| (j, i));
    let tau = config.potential_scale;
    let h_scaled: Vec<f32> = h.iter().map(|v| v / tau).collect();
    pair_loss(ordered, n, (&packed.levels, &h_scaled), (config.progress_scale, config.w_phi / tau), d_h)
}

/// Eq. 8, `mean_{failed d} max(0, G(d) − min_{successful d'} G(d') + margin)`, 0 unless the step holds
/// both outcomes; adds `weight ×` its gradient with respect to the segment returns to `d_returns`.
fn loss_rank(packed: &PackedDemos, returns: &[f32], config: &TrainerConfig, d_returns: &mut [f32]) -> f64 {
    let demos = packed.demos;
    let (successful, failed): (Vec<usize>, Vec<usize>) =
        (0..demos.len()).partition(|&d| demos[d].final_progress() >= config.success_threshold);
    if successful.is_empty() || failed.is_empty() {
        return 0.0;
    }
    let (worst_success, worst_return) = successful
        .iter()
        .map(|&d| (d, packed.demo_return(returns, d)))
        .fold((successful[0], f32::INFINITY), |best, cur| if cur.1 < best.1 { cur } else { best });
    let mut loss = 0.0;
    for &f in &failed {
        let hinge = packed.demo_return(returns, f) - worst_return + config.rank_margin;
        if hinge > 0.0 {
            loss += hinge as f64 / failed.len() as f64;
            let d_x = config.w_rank / failed.len() as f32;
            packed.spans[f].segments.clone().for_each(|k| d_returns[k] += d_x);
            packed.spans[worst_success].segments.clone().for_each(|k| d_returns[k] -= d_x);
        }
    }
    loss
}

/// Evaluates the four shaping losses over `demos` with the weights and constants of `config`; adds the
/// gradient of their weighted sum to `grads`. The losses add their gradients into one buffer in turn (the
/// order of the sums is that of the former single function, so results are bit for bit the same).
pub fn shaping_loss(
    net: &RewardNet,
    demos: &[&Demo],
    config: &TrainerConfig,
    grads: Option<&mut NetParams>,
) -> Result<ShapingLosses> {
    let packed = PackedDemos::new(net, demos)?;
    let (g, g_cache) = net.params.reward.forward_train(packed.g_input(net)?);
    let (h, h_cache) = net.params.potential.forward_train(packed.h_input(net)?);
    let mut returns = packed.segment_returns(&g);
    let span = match config.shape_target {
        ShapeTarget::G => None,
        ShapeTarget::F => Some(net.params.potential.forward_train(packed.span_input(net)?)),
    };
    if let Some((h_span, _)) = &span {
        for (r, p) in returns.iter_mut().zip(packed.potential_returns(h_span, net.gamma)) {
            *r += p;
        }
    }
    let mut d_returns = vec![0.0f32; returns.len()];
    let mut d_h = Array1::<f32>::zeros(h.len());
    let mut losses = ShapingLosses {
        r: loss_r(&packed, &returns, config, &mut d_returns),
        rr: loss_rr(&packed, &returns, config.progress_scale, config.w_rr, &mut d_returns),
        phi: loss_phi(&packed, h.as_slice().expect("fresh output"), config, d_h.as_slice_mut().expect("fresh")),
        rank: loss_rank(&packed, &returns, config, &mut d_returns),
        total: 0.0,
    };
    losses.total = config.w_r as f64 * losses.r
        + config.w_rr as f64 * losses.rr
        + config.w_phi as f64 * losses.phi
        + config.w_rank as f64 * losses.rank;
    if let Some(grads) = grads {
        net.params.reward.backward(&g_cache, &packed.spread(&d_returns).view(), &mut grads.reward);
        net.params.potential.backward(&h_cache, &d_h.view(), &mut grads.potential);
        if let Some((h_span, span_cache)) = &span {
            let d_span = packed.spread_potential(&d_returns, net.gamma, h_span.len());
            net.params.potential.backward(span_cache, &d_span.view(), &mut grads.potential);
        }
    }
    check_finite("shaping loss", [losses.total as f32].iter())?;
    Ok(losses)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::{assert_gradients_match_finite_differences, random_states};
    use crate::trainer::tests::test_config;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn params(w: [f32; 4]) -> TrainerConfig {
        let mut config = test_config();
        (config.w_r, config.w_rr, config.w_phi, config.w_rank) = (w[0], w[1], w[2], w[3]);
        (config.progress_scale, config.success_threshold, config.rank_margin) = (10.0, 90.0, 0.5);
        config.potential_scale = 2.5;
        config
    }

    fn demos(rng: &mut ChaCha8Rng) -> Vec<Demo> {
        vec![
            Demo::new(random_states(13, 4, rng), vec![0, 3, 7, 12], vec![0.0, 30.0, 60.0, 95.0]).expect("valid"),
            Demo::new(random_states(9, 4, rng), vec![0, 4, 8], vec![5.0, 40.0, 35.0]).expect("valid"),
            Demo::new(random_states(11, 4, rng), vec![1, 2, 6, 9, 10], vec![0.0, 10.0, 50.0, 70.0, 100.0])
                .expect("valid"),
            Demo::new(random_states(6, 4, rng), vec![0, 5], vec![0.0, 20.0]).expect("valid"),
        ]
    }

    #[test]
    fn gradient_matches_finite_differences_for_each_loss_and_their_sum() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut net = RewardNet::new(4, &[6, 5], 0.9, 2, None).expect("valid");
        net.norm.update(&random_states(30, 4, &mut rng).view());
        let demos = demos(&mut rng);
        let refs: Vec<&Demo> = demos.iter().collect();
        for w in [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.7, 1.3, 0.4, 2.0],
        ] {
            for (target, pairs, form) in [
                (ShapeTarget::G, PhiPairs::Demo, ShapeForm::Bce),
                (ShapeTarget::F, PhiPairs::All, ShapeForm::Bce),
                (ShapeTarget::F, PhiPairs::Demo, ShapeForm::Corr),
                (ShapeTarget::G, PhiPairs::Demo, ShapeForm::Corr),
            ] {
                let p = TrainerConfig { shape_target: target, phi_pairs: pairs, shape_form: form, ..params(w) };
                assert_gradients_match_finite_differences(&mut net, |net, grads| {
                    shaping_loss(net, &refs, &p, grads).expect("valid").total
                });
            }
        }
    }

    #[test]
    fn f_returns_add_the_discounted_potential_steps_to_g() {
        let mut rng = ChaCha8Rng::seed_from_u64(29);
        let net = RewardNet::new(4, &[5], 0.9, 3, None).expect("valid");
        let demos = demos(&mut rng);
        let refs: Vec<&Demo> = vec![&demos[2], &demos[3]];
        let packed = PackedDemos::new(&net, &refs).expect("valid");
        let g = net.params.reward.forward(&packed.g_input(&net).expect("ok").view());
        let h = net.params.potential.forward(&packed.span_input(&net).expect("ok").view());
        let f = packed.potential_returns(&h, 0.9);
        // demo 1's only segment covers its steps 0..5, rows 9..14 of g and 10..16 of the spans
        let expected: f32 = (0..5).map(|t| 0.9 * h[10 + t + 1] - h[10 + t]).sum();
        assert!((f[4] - expected).abs() < 1e-6, "{} vs {expected}", f[4]);
        assert_eq!(h.len(), g.len() + 2);
    }

    #[test]
    fn packing_lays_the_demos_end_to_end() {
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let net = RewardNet::new(4, &[3], 0.9, 0, None).expect("valid");
        let demos = demos(&mut rng);
        let refs: Vec<&Demo> = vec![&demos[2], &demos[3]]; // boundaries [1, 2, 6, 9, 10] and [0, 5]
        let packed = PackedDemos::new(&net, &refs).expect("valid");
        assert_eq!(packed.segment_rows, [0..1, 1..5, 5..8, 8..9, 9..14]);
        assert_eq!(packed.spans.iter().map(|s| s.segments.clone()).collect::<Vec<_>>(), [0..4, 4..5]);
        assert_eq!(packed.spans.iter().map(|s| s.boundaries.clone()).collect::<Vec<_>>(), [0..5, 5..7]);
        assert_eq!(packed.levels, [0.0, 0.1, 0.5, 0.7, 1.0, 0.0, 0.2]);
        assert_eq!(packed.gains.len(), 5);
        assert_eq!(packed.g_input(&net).expect("ok").nrows(), 14);
        assert_eq!(packed.h_input(&net).expect("ok").nrows(), 7);
        let d_g = packed.spread(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(d_g.to_vec(), [1.0, 2.0, 2.0, 2.0, 2.0, 3.0, 3.0, 3.0, 4.0, 5.0, 5.0, 5.0, 5.0, 5.0]);
        assert_eq!(packed.demo_return(&[1.0, 2.0, 3.0, 4.0, 5.0], 0), 10.0);
        assert!(PackedDemos::new(&net, &[]).is_err());
        let wide = Demo::new(Array2::zeros((3, 5)), vec![0, 2], vec![0.0, 1.0]).expect("valid");
        assert!(PackedDemos::new(&net, &[&wide]).is_err());
    }

    #[test]
    fn rank_loss_is_active_only_with_both_outcomes() {
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        let net = RewardNet::new(4, &[8], 0.9, 3, None).expect("valid");
        let demos = demos(&mut rng);
        let mut p = params([1.0; 4]);
        p.rank_margin = 100.0;
        let only_success: Vec<&Demo> = vec![&demos[0], &demos[2]];
        assert_eq!(shaping_loss(&net, &only_success, &p, None).expect("ok").rank, 0.0);
        let only_failed: Vec<&Demo> = vec![&demos[1], &demos[3]];
        assert_eq!(shaping_loss(&net, &only_failed, &p, None).expect("ok").rank, 0.0);
        // With a margin far above any return gap the hinge is active.
        let mixed: Vec<&Demo> = demos.iter().collect();
        assert!(shaping_loss(&net, &mixed, &p, None).expect("ok").rank > 0.0);
    }

    #[test]
    fn reward_loss_is_minimal_when_returns_equal_scaled_progress() {
        // One segment per demo, g ≡ c: G = c·len. loss_r is minimised at G = κ·Δp̂.
        let net = RewardNet::new(2, &[3], 0.9, 0, None).expect("valid");
        let states = Array2::<f32>::zeros((5, 2));
        let demo = Demo::new(states, vec![0, 4], vec![20.0, 60.0]).expect("valid");
        let p = params([1.0, 0.0, 0.0, 0.0]);
        let loss_at = |c: f32| {
            let mut n = net.clone();
            n.params.reward.fill(0.0);
            let last = n.params.reward.layers.len() - 1;
            n.params.reward.layers[last].bias[0] = c;
            shaping_loss(&n, &[&demo], &p, None).expect("ok").r
        };
        let optimum = 10.0 * 0.4 / 4.0;
        assert!(loss_at(optimum) < loss_at(optimum + 0.1));
        assert!(loss_at(optimum) < loss_at(optimum - 0.1));
    }

    #[test]
    fn potential_loss_is_flat_where_h_equals_the_potential_scale_times_scaled_progress() {
        let net = RewardNet::new(2, &[3], 0.9, 0, None).expect("valid");
        let demo = Demo::new(Array2::<f32>::zeros((5, 2)), vec![0, 2, 4], vec![10.0, 40.0, 90.0]).expect("valid");
        let demos = [&demo];
        let packed = PackedDemos::new(&net, &demos).expect("ok");
        let config = params([0.0, 0.0, 1.0, 0.0]);
        let gradient_at = |h: &[f32]| {
            let mut d_h = vec![0.0; 3];
            loss_phi(&packed, h, &config, &mut d_h);
            d_h.iter().map(|d| d.abs()).fold(0.0, f32::max)
        };
        let fitted: Vec<f32> = [0.1, 0.4, 0.9].iter().map(|p| 2.5 * 10.0 * p).collect();
        let unscaled: Vec<f32> = [0.1, 0.4, 0.9].iter().map(|p| 10.0 * p).collect();
        assert!(gradient_at(&fitted) < 1e-6, "{}", gradient_at(&fitted));
        assert!(gradient_at(&unscaled) > 1e-2);
    }

    #[test]
    fn corr_loss_is_one_minus_pearson_and_ignores_scale_and_offset() {
        let signal = [0.0, 0.1, 0.4, 0.2, 0.9];
        let values = [1.0, 2.5, 2.0, 7.0, 30.0];
        let mut grad = [0.0; 5];
        let loss = corr_loss(&signal, &values, 1.0, &mut grad);
        let (n, ms, mv) = (5.0, 0.32, 8.5);
        let cov: f64 = signal.iter().zip(&values).map(|(&s, &v)| (s as f64 - ms) * (v as f64 - mv)).sum::<f64>() / n;
        let var = |x: &[f32], m: f64| x.iter().map(|&a| (a as f64 - m).powi(2)).sum::<f64>() / n;
        let rho = cov / ((var(&signal, ms) + CORR_EPS).sqrt() * (var(&values, mv) + CORR_EPS).sqrt());
        assert!((loss - (1.0 - rho)).abs() < 1e-9, "{loss} vs {}", 1.0 - rho);
        let scaled: Vec<f32> = values.iter().map(|v| 100.0 * v - 3.0).collect();
        let mut unused = [0.0; 5];
        assert!((corr_loss(&signal, &scaled, 1.0, &mut unused) - loss).abs() < 1e-6);
        let aligned: Vec<f32> = signal.iter().map(|s| 4.0 * s + 1.0).collect();
        assert!(corr_loss(&signal, &aligned, 1.0, &mut unused) < 1e-4);
        let mut none = [0.0; 5];
        assert_eq!(corr_loss(&[0.5; 5], &values, 1.0, &mut none), 0.0);
        assert_eq!(none, [0.0; 5], "no spread in the signal: no gradient");
    }

    #[test]
    fn invalid_demos_are_rejected() {
        let s = Array2::<f32>::zeros((6, 2));
        assert!(Demo::new(s.clone(), vec![0, 3, 5], vec![0.0, 50.0, 100.0]).is_ok());
        assert!(Demo::new(s.clone(), vec![0, 3, 6], vec![0.0, 50.0, 100.0]).is_err(), "beyond the last state");
        assert!(Demo::new(s.clone(), vec![0, 3, 3], vec![0.0, 50.0, 100.0]).is_err(), "not increasing");
        assert!(Demo::new(s.clone(), vec![-1, 3], vec![0.0, 50.0]).is_err(), "negative");
        assert!(Demo::new(s.clone(), vec![0, 3], vec![0.0, 101.0]).is_err(), "progress > 100");
        assert!(Demo::new(s.clone(), vec![0, 3], vec![f32::NAN, 1.0]).is_err(), "NaN progress");
        assert!(Demo::new(s.clone(), vec![0, 3], vec![0.0]).is_err(), "length mismatch");
        assert!(Demo::new(s.clone(), vec![0], vec![0.0]).is_err(), "no segment");
        let mut bad = s.clone();
        bad[[2, 1]] = f32::INFINITY;
        assert!(Demo::new(bad, vec![0, 3], vec![0.0, 1.0]).is_err(), "non-finite state");
    }
}
