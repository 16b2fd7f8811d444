//! Seeding. Every random draw in rbms comes from a [`SimRng`] built from an
//! explicit `u64` seed; independent streams (data, evaluation, MFMC starts,
//! restarts, one stream per episode) are derived with [`derive_seed`] so that
//! results do not depend on how work is split across threads.

use rand::SeedableRng;

/// The one random number generator used everywhere: ChaCha8 is portable
/// (same output on every platform) and fast enough for simulation.
pub type SimRng = rand_chacha::ChaCha8Rng;

/// SplitMix64 finaliser: a cheap, well-mixed bijection on `u64`.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Named sub-streams of one seed, so that e.g. the evaluation rollouts never
/// share random numbers with the training data drawn from the same seed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    /// Training data: one child per collected episode.
    Data = 1,
    /// True-system evaluation: one child per rollout.
    Evaluation = 2,
    /// The MFMC estimator's start states.
    MfmcStarts = 3,
    /// The RBMS restart points.
    Search = 4,
    /// The ML fit's random starts.
    Fit = 5,
    /// MFMC bootstrap resamples: one child per resample.
    Bootstrap = 6,
    /// The sensitivity diagnostic's parameter draws: one child per draw.
    Sensitivity = 7,
    /// The start states that judge RBMS's finalists again.
    Finalists = 8,
    /// The lack-of-fit test's queried transitions and resamples.
    LackOfFit = 9,
}

/// The seed of child `index` of `stream` under `parent`.
pub fn derive_seed(parent: u64, stream: Stream, index: u64) -> u64 {
    mix(mix(mix(parent) ^ stream as u64) ^ index.wrapping_mul(0xD6E8_FEB8_6659_FD93))
}

/// A generator for child `index` of `stream` under `parent`.
pub fn rng_for(parent: u64, stream: Stream, index: u64) -> SimRng {
    SimRng::seed_from_u64(derive_seed(parent, stream, index))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_differ_and_repeat() {
        let a: u64 = rng_for(7, Stream::Data, 0).random();
        let b: u64 = rng_for(7, Stream::Evaluation, 0).random();
        let c: u64 = rng_for(7, Stream::Data, 1).random();
        let a2: u64 = rng_for(7, Stream::Data, 0).random();
        assert_ne!(a, b);
        assert_ne!(a, c);
        assert_eq!(a, a2);
    }
}
