//! The four progress-shaping losses (eq. 5-8, as made precise in ARCHITECTURE.md section 3).
//!
//! A demo's states `s_0..s_T` carry progress `p_k` at boundaries `b_0 < … < b_K`. With `p̂ = p/100`,
//! `Δp̂_k = p̂_k − p̂_{k−1}`, segment returns `G_k = Σ_{t=b_{k−1}}^{b_k−1} g(ŝ_t)` and `h_k = h(ŝ_{b_k})`:
//! - `loss_r    = mean_k BCE(σ(κΔp̂_k), G_k)` over every segment of the step's demos;
//! - `loss_rr   = mean BCE(σ(κ(Δp̂_i − Δp̂_j)), G_i − G_j)` over segment pairs i < j of one demo;
//! - `loss_phi  = mean BCE(σ(κ(p̂_j − p̂_i)), h_j − h_i)` over boundary pairs i < j of one demo;
//! - `loss_rank = mean_{failed d} max(0, G(d) − min_{successful d'} G(d') + margin)`, 0 unless the step
//!   holds both failed and successful demos (success: final progress ≥ threshold).

use ndarray::{concatenate, Array1, Array2, ArrayView2, Axis};

use crate::airl::{bce_with_logits, sigmoid};
use crate::error::Result;
use crate::reward::{check_finite, NetParams, RewardNet};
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

    pub fn final_progress(&self) -> f32 {
        self.progress[self.progress.len() - 1]
    }
}

/// Weights and constants of the shaping losses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShapingParams {
    pub w_r: f32,
    pub w_rr: f32,
    pub w_phi: f32,
    pub w_rank: f32,
    pub progress_scale: f32,
    pub success_threshold: f32,
    pub rank_margin: f32,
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

/// Evaluates the shaping losses over `demos`; adds the gradient of the weighted sum to `grads`.
pub fn shaping_loss(
    net: &RewardNet,
    demos: &[&Demo],
    params: &ShapingParams,
    grads: Option<&mut NetParams>,
) -> Result<ShapingLosses> {
    if demos.is_empty() {
        return Err(value_err!("shaping needs at least one annotated demo"));
    }
    for demo in demos {
        if demo.states.ncols() != net.obs_dim {
            return Err(shape_err!(
                "annotated demo states have width {} but the net expects {}",
                demo.states.ncols(),
                net.obs_dim
            ));
        }
    }
    let kappa = params.progress_scale;
    // Rows fed to g (every step inside the annotated span) and to h (every boundary state).
    let g_views: Vec<ArrayView2<f32>> =
        demos.iter().map(|d| d.states.slice(ndarray::s![d.boundaries[0]..d.boundaries[d.n_segments()], ..])).collect();
    let h_rows: Vec<Array2<f32>> = demos.iter().map(|d| d.states.select(Axis(0), &d.boundaries)).collect();
    let h_views: Vec<ArrayView2<f32>> = h_rows.iter().map(|a| a.view()).collect();
    let g_input = net.normalize(&concatenate(Axis(0), &g_views).map_err(|e| shape_err!("{e}"))?.view());
    let h_input = net.normalize(&concatenate(Axis(0), &h_views).map_err(|e| shape_err!("{e}"))?.view());
    let (g, g_cache) = net.params.reward.forward_train(g_input);
    let (h, h_cache) = net.params.potential.forward_train(h_input);

    // Segment returns G_k per demo, flattened; offsets into g, G and h per demo.
    let mut seg_returns: Vec<f32> = Vec::new();
    let mut seg_offset = Vec::with_capacity(demos.len());
    let mut h_offset = Vec::with_capacity(demos.len());
    let (mut g_pos, mut h_pos) = (0usize, 0usize);
    let mut g_row_offset = Vec::with_capacity(demos.len());
    for d in demos {
        seg_offset.push(seg_returns.len());
        h_offset.push(h_pos);
        g_row_offset.push(g_pos);
        for k in 1..=d.n_segments() {
            let len = d.boundaries[k] - d.boundaries[k - 1];
            seg_returns.push(g.slice(ndarray::s![g_pos..g_pos + len]).sum());
            g_pos += len;
        }
        h_pos += d.boundaries.len();
    }
    let mut d_seg = vec![0.0f32; seg_returns.len()];
    let mut d_h = Array1::<f32>::zeros(h.len());
    let mut losses = ShapingLosses::default();

    // eq. 5 and eq. 6 (segment pairs of one demo).
    let (n_segments, n_seg_pairs, n_boundary_pairs) = demos.iter().fold((0usize, 0usize, 0usize), |acc, d| {
        let k = d.n_segments();
        (acc.0 + k, acc.1 + k * (k - 1) / 2, acc.2 + (k + 1) * k / 2)
    });
    for (d, demo) in demos.iter().enumerate() {
        let p: Vec<f32> = demo.progress.iter().map(|p| p / 100.0).collect();
        let dp: Vec<f32> = p.windows(2).map(|w| w[1] - w[0]).collect();
        let returns = &seg_returns[seg_offset[d]..seg_offset[d] + dp.len()];
        for k in 0..dp.len() {
            let target = sigmoid(kappa * dp[k]);
            losses.r += bce_with_logits(target, returns[k]) / n_segments as f64;
            d_seg[seg_offset[d] + k] += params.w_r * (sigmoid(returns[k]) - target) / n_segments as f32;
        }
        for i in 0..dp.len() {
            for j in i + 1..dp.len() {
                let target = sigmoid(kappa * (dp[i] - dp[j]));
                let x = returns[i] - returns[j];
                losses.rr += bce_with_logits(target, x) / n_seg_pairs as f64;
                let d_x = params.w_rr * (sigmoid(x) - target) / n_seg_pairs as f32;
                d_seg[seg_offset[d] + i] += d_x;
                d_seg[seg_offset[d] + j] -= d_x;
            }
        }
        // eq. 7 (boundary pairs of one demo).
        let hs = h_offset[d];
        for i in 0..p.len() {
            for j in i + 1..p.len() {
                let target = sigmoid(kappa * (p[j] - p[i]));
                let x = h[hs + j] - h[hs + i];
                losses.phi += bce_with_logits(target, x) / n_boundary_pairs as f64;
                let d_x = params.w_phi * (sigmoid(x) - target) / n_boundary_pairs as f32;
                d_h[hs + j] += d_x;
                d_h[hs + i] -= d_x;
            }
        }
    }

    // eq. 8: failed demos must earn less than the worst successful one.
    let demo_return =
        |d: usize| -> f32 { seg_returns[seg_offset[d]..seg_offset[d] + demos[d].n_segments()].iter().sum() };
    let (successful, failed): (Vec<usize>, Vec<usize>) =
        (0..demos.len()).partition(|&d| demos[d].final_progress() >= params.success_threshold);
    if !successful.is_empty() && !failed.is_empty() {
        let (worst_success, worst_return) = successful
            .iter()
            .map(|&d| (d, demo_return(d)))
            .fold((successful[0], f32::INFINITY), |best, cur| if cur.1 < best.1 { cur } else { best });
        for &f in &failed {
            let hinge = demo_return(f) - worst_return + params.rank_margin;
            if hinge > 0.0 {
                losses.rank += hinge as f64 / failed.len() as f64;
                let d_x = params.w_rank / failed.len() as f32;
                for k in 0..demos[f].n_segments() {
                    d_seg[seg_offset[f] + k] += d_x;
                }
                for k in 0..demos[worst_success].n_segments() {
                    d_seg[seg_offset[worst_success] + k] -= d_x;
                }
            }
        }
    }
    losses.total = params.w_r as f64 * losses.r
        + params.w_rr as f64 * losses.rr
        + params.w_phi as f64 * losses.phi
        + params.w_rank as f64 * losses.rank;

    if let Some(grads) = grads {
        // ∂G_k/∂g_t = 1 for every step t of segment k.
        let mut d_g = Array1::<f32>::zeros(g.len());
        for (d, demo) in demos.iter().enumerate() {
            let mut pos = g_row_offset[d];
            for k in 1..=demo.n_segments() {
                let len = demo.boundaries[k] - demo.boundaries[k - 1];
                d_g.slice_mut(ndarray::s![pos..pos + len]).fill(d_seg[seg_offset[d] + k - 1]);
                pos += len;
            }
        }
        net.params.reward.backward(&g_cache, &d_g.view(), &mut grads.reward);
        net.params.potential.backward(&h_cache, &d_h.view(), &mut grads.potential);
    }
    check_finite("shaping loss", [losses.total as f32].iter())?;
    Ok(losses)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::{assert_gradients_match_finite_differences, random_states};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn params(w: [f32; 4]) -> ShapingParams {
        ShapingParams {
            w_r: w[0],
            w_rr: w[1],
            w_phi: w[2],
            w_rank: w[3],
            progress_scale: 10.0,
            success_threshold: 90.0,
            rank_margin: 0.5,
        }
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
            let p = params(w);
            assert_gradients_match_finite_differences(&mut net, |net, grads| {
                shaping_loss(net, &refs, &p, grads).expect("valid").total
            });
        }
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
