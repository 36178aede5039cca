//! Helpers shared by the unit tests: random data and a finite-difference gradient check.

use ndarray::{Array1, Array2};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::airl::Batch;
use crate::reward::{NetParams, RewardNet};

pub fn random_states(rows: usize, cols: usize, rng: &mut ChaCha8Rng) -> Array2<f32> {
    Array2::from_shape_simple_fn((rows, cols), || rng.random_range(-2.0f32..2.0))
}

pub fn random_batch(n: usize, dim: usize, rng: &mut ChaCha8Rng) -> Batch {
    let terminated = Array1::from_shape_simple_fn(n, || if rng.random_range(0.0f32..1.0) < 0.3 { 1.0 } else { 0.0 });
    let log_pi = Array1::from_shape_simple_fn(n, || rng.random_range(-3.0f32..1.0));
    Batch::new(random_states(n, dim, rng), random_states(n, dim, rng), terminated, log_pi).expect("valid batch")
}

/// Compares the analytic gradient of `loss` with central differences on every parameter.
/// `loss(net, Some(grads))` must add its gradient into `grads` and return the loss value.
pub fn assert_gradients_match_finite_differences(
    net: &mut RewardNet,
    loss: impl Fn(&RewardNet, Option<&mut NetParams>) -> f64,
) {
    let mut grads = net.params.zeros_like();
    loss(net, Some(&mut grads));
    let analytic: Vec<Vec<f32>> = grads.slices().into_iter().map(<[f32]>::to_vec).collect();
    let scale = analytic.iter().flatten().fold(0.0f32, |m, g| m.max(g.abs())) as f64;
    assert!(scale > 0.0, "the gradient is identically zero: the check would be vacuous");
    // Small enough that few ReLU kinks fall inside ±h, large enough for f32 rounding.
    let h = 3e-4f32;
    for (t, tensor) in analytic.iter().enumerate() {
        for (i, &a) in tensor.iter().enumerate() {
            let original = net.params.slices_mut()[t][i];
            net.params.slices_mut()[t][i] = original + h;
            let plus = loss(net, None);
            net.params.slices_mut()[t][i] = original - h;
            let minus = loss(net, None);
            net.params.slices_mut()[t][i] = original;
            let numeric = (plus - minus) / (2.0 * h as f64);
            let tolerance = 2e-2 * (a as f64).abs() + 2e-3 * scale;
            assert!(
                (numeric - a as f64).abs() <= tolerance,
                "tensor {t} index {i}: numeric {numeric} vs analytic {a} (scale {scale})"
            );
        }
    }
}
