//! The trainer's draws: the demos of each shaping step and the rows of each discriminator minibatch.
//!
//! One ChaCha8 stream, seeded by the trainer's seed (stream 1, apart from the weight initialisation's),
//! serves both, so a trainer's whole sequence of draws follows from its seed; either backend draws from
//! a [`Sampler`], and the trainer file stores its position.

use rand::seq::index;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The trainer's random draws.
#[derive(Clone, Debug, PartialEq)]
pub struct Sampler {
    pub rng: ChaCha8Rng,
}

impl Sampler {
    /// The draws of a trainer seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(1);
        Sampler { rng }
    }

    /// `per_step` demo indices (into `n_data` dataset demos, then `n_online` online ones): half from each
    /// kind (the dataset's get the odd one), topped up from the other kind when one has too few.
    pub fn demos(&mut self, n_data: usize, n_online: usize, per_step: usize) -> Vec<usize> {
        let k = per_step.min(n_data + n_online);
        if n_online == 0 {
            return index::sample(&mut self.rng, n_data, k).into_vec();
        }
        let k_data = k.div_ceil(2).min(n_data).max(k.saturating_sub(n_online));
        let mut out = index::sample(&mut self.rng, n_data, k_data).into_vec();
        out.extend(index::sample(&mut self.rng, n_online, k - k_data).into_iter().map(|i| n_data + i));
        out
    }

    /// Rows of one discriminator minibatch of `size` of a set of `n` transitions; None when the step uses
    /// the whole set (`size` 0 or at least `n`).
    pub fn minibatch(&mut self, n: usize, size: usize) -> Option<Vec<usize>> {
        (size != 0 && size < n).then(|| index::sample(&mut self.rng, n, size).into_vec())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_draws_the_same_and_online_demos_fill_at_most_half() {
        let (mut a, mut b) = (Sampler::new(3), Sampler::new(3));
        assert_eq!(a.demos(10, 4, 6), b.demos(10, 4, 6));
        let drawn = a.demos(10, 4, 6);
        assert_eq!(drawn.len(), 6);
        assert_eq!(drawn.iter().filter(|&&i| i >= 10).count(), 3);
        assert!(a.demos(2, 10, 6).iter().filter(|&&i| i < 2).count() == 2); // topped up from online
        assert_ne!(Sampler::new(4).demos(100, 0, 8), Sampler::new(3).demos(100, 0, 8));
    }

    #[test]
    fn a_minibatch_is_drawn_only_when_smaller_than_the_set() {
        let mut s = Sampler::new(0);
        assert_eq!(s.minibatch(5, 0), None);
        assert_eq!(s.minibatch(5, 5), None);
        let rows = s.minibatch(50, 8).expect("drawn");
        assert_eq!(rows.len(), 8);
        assert!(rows.iter().all(|&r| r < 50));
    }
}
