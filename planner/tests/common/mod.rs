//! Helpers shared by the filter tests.

/// A small deterministic generator in [-1, 1].
pub struct Lcg(pub u64);
impl Lcg {
    pub fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// The two promises of a closed-loop filter run: the filter acted (more than 20 changed
/// controls) and every pair kept the guaranteed clearance.
#[allow(dead_code)] // each test binary compiles this module; the planar filter's does not use it
pub fn assert_acted_and_safe(seed: u64, modified: usize, min: f64, clearance: f64) {
    assert!(
        modified > 20,
        "seed {seed}: the filter should act ({modified})"
    );
    assert!(
        min >= clearance,
        "seed {seed}: min {min} < clearance {clearance}"
    );
}
