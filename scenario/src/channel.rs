//! The broadcast channel model of `[comms] mode = "broadcast"`: whether one broadcast reaches
//! one receiver.
//!
//! A broadcast of robot `j` sent at tick `s` is heard by robot `i` at tick `s + delay` iff
//! the two were within the communication radius at tick `s` (the caller's check: positions
//! are not known here) and it is not dropped. It is dropped iff
//! `uniform(seed, s, j, i) < drop`, where `uniform` is a pure hash of the four numbers
//! (SplitMix64 finalizers chained over them, the top 53 bits as a number in `[0, 1)`).
//! Nothing depends on the order in which processes run or draw: every agent evaluates the
//! draws of its own incoming links, and any other process (a test, an analysis) gets the same
//! answer for the same link. Different links and ticks are independent Bernoulli(`drop`)
//! trials as far as SplitMix64's avalanche allows (tested against the binomial).

/// Domain tag mixed into the seed, so that the channel's draws are unrelated to the goal
/// permutation drawn from the same scenario seed.
const DOMAIN: u64 = 0x636f_6d6d_735f_6472; // "comms_dr"

/// The SplitMix64 output function (Steele, Lea, Flood 2014): a bijective mixer of 64 bits.
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The uniform draw in `[0, 1)` of the link `sender -> receiver` for the broadcast of tick
/// `tick`.
pub fn uniform(seed: u64, tick: u64, sender: u64, receiver: u64) -> f64 {
    let mut h = splitmix64(seed ^ DOMAIN);
    for v in [tick, sender, receiver] {
        h = splitmix64(h ^ v);
    }
    // 53 bits: every value is exactly representable and below 1.
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A lossy, delayed broadcast channel (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Channel {
    /// Seed of the draws (the scenario seed).
    pub seed: u64,
    /// Drop probability, `0..=1`.
    pub drop: f64,
    /// Delay in ticks: a broadcast of tick `s` is heard at tick `s + delay`.
    pub delay: u64,
}

impl Channel {
    /// Whether the broadcast of `sender` at tick `sent` is lost on its way to `receiver`.
    /// `drop = 0` never drops and `drop = 1` always does (the draw is below 1).
    pub fn dropped(&self, sent: u64, sender: usize, receiver: usize) -> bool {
        self.drop > 0.0 && uniform(self.seed, sent, sender as u64, receiver as u64) < self.drop
    }

    /// The tick whose broadcasts are heard at tick `now` (`None` before the first arrives).
    pub fn sent_at(&self, now: u64) -> Option<u64> {
        now.checked_sub(self.delay)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Over `n` independent links with drop probability `q`, the number dropped is
    /// Binomial(n, q): its mean is `n q` and its standard deviation `sqrt(n q (1 - q))`. The
    /// test accepts 5 standard deviations (a false failure has probability ~6e-7 for a fixed
    /// seed; the seeds are fixed, so the test is deterministic anyway).
    #[test]
    fn drop_rate_matches_the_probability_within_the_binomial_spread() {
        for &(seed, q) in &[(1u64, 0.1), (2, 0.3), (7, 0.5), (3, 0.01), (4, 0.9)] {
            let ch = Channel {
                seed,
                drop: q,
                delay: 0,
            };
            let (ticks, robots) = (400u64, 25usize);
            let mut n = 0u64;
            let mut dropped = 0u64;
            for k in 0..ticks {
                for j in 0..robots {
                    for i in 0..robots {
                        if i != j {
                            n += 1;
                            dropped += u64::from(ch.dropped(k, j, i));
                        }
                    }
                }
            }
            let mean = n as f64 * q;
            let sd = (n as f64 * q * (1.0 - q)).sqrt();
            let z = (dropped as f64 - mean) / sd;
            assert!(
                z.abs() < 5.0,
                "seed {seed} q {q}: {dropped} of {n}, z = {z:.2}"
            );
        }
    }

    /// Independence of the two directions of a link and of consecutive ticks: the joint drop
    /// frequency of (j -> i, i -> j) and of (tick k, k + 1) is `q^2` within the binomial
    /// spread (a correlated hash would give up to `q`).
    #[test]
    fn draws_of_related_links_are_independent() {
        let q = 0.3;
        let ch = Channel {
            seed: 11,
            drop: q,
            delay: 0,
        };
        let (mut n, mut both_dir, mut both_tick) = (0u64, 0u64, 0u64);
        for k in 0..300 {
            for j in 0..20 {
                for i in (j + 1)..20 {
                    n += 1;
                    both_dir += u64::from(ch.dropped(k, j, i) && ch.dropped(k, i, j));
                    both_tick += u64::from(ch.dropped(k, j, i) && ch.dropped(k + 1, j, i));
                }
            }
        }
        let p = q * q;
        let sd = (n as f64 * p * (1.0 - p)).sqrt();
        for (what, c) in [("directions", both_dir), ("ticks", both_tick)] {
            let z = (c as f64 - n as f64 * p) / sd;
            assert!(z.abs() < 5.0, "{what}: {c} of {n}, z = {z:.2}");
        }
    }

    #[test]
    fn same_seed_same_draws_other_seed_other_draws() {
        let a = Channel {
            seed: 5,
            drop: 0.5,
            delay: 0,
        };
        let b = Channel { seed: 6, ..a };
        let draws = |c: &Channel| -> Vec<bool> {
            (0..50)
                .flat_map(|k| (0..8).map(move |j| (k, j)))
                .map(|(k, j)| c.dropped(k, j, 3))
                .collect()
        };
        assert_eq!(draws(&a), draws(&a));
        assert_eq!(uniform(5, 10, 2, 3), uniform(5, 10, 2, 3));
        // 400 fair coins agreeing by chance: probability 2^-400.
        assert_ne!(draws(&a), draws(&b));
        // The link is directed: (j -> i) and (i -> j) are different draws.
        assert_ne!(uniform(5, 10, 2, 3), uniform(5, 10, 3, 2));
    }

    #[test]
    fn extreme_probabilities_and_delay() {
        let never = Channel {
            seed: 1,
            drop: 0.0,
            delay: 2,
        };
        let always = Channel { drop: 1.0, ..never };
        for k in 0..100 {
            assert!(!never.dropped(k, 0, 1));
            assert!(always.dropped(k, 0, 1));
        }
        assert_eq!(never.sent_at(0), None);
        assert_eq!(never.sent_at(1), None);
        assert_eq!(never.sent_at(2), Some(0));
        assert_eq!(never.sent_at(10), Some(8));
        assert_eq!(Channel { delay: 0, ..never }.sent_at(0), Some(0));
        for x in [0u64, 1, u64::MAX] {
            let u = uniform(x, x, x, x);
            assert!((0.0..1.0).contains(&u));
        }
    }
}
