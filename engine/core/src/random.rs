//! Named random streams: one per purpose, so that turning one error model
//! on leaves every other draw unchanged (common random numbers).
//!
//! A task draws its object points, the lab's pixel noise, the runtime
//! set-point's noise, each servo leg's pixel noise, the arm's kinematic
//! errors and the markers' errors. With one stream for all of them, any
//! extra draw (a `with_errors` call, a servo leg that runs one cycle more)
//! shifts every later draw, and a with/without comparison at one seed is no
//! longer paired. Here the `k`-th stream of purpose `p` under seed `s` is a
//! ChaCha12 generator ([`rand::rngs::StdRng`]) keyed by `(s, p, k)` alone:
//!
//! `stream(s, p, k) = StdRng::from_seed(le(s) || le(id(p)) || le(k) || TAG)`
//!
//! so it depends on nothing else the script did. The index `k` counts the
//! calls of that purpose (the second `servo` of a script takes servo stream
//! 1), so inserting a call of the *same* purpose earlier in a script does
//! shift the later ones of that purpose, and only those.

use rand::rngs::StdRng;
use rand::SeedableRng;

/// What a stream is drawn for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Purpose {
    /// Random object geometry (`cube_points`).
    ObjectPoints,
    /// The lab rig's pixel noise while planning (`plan_grasp`).
    LabNoise,
    /// The runtime cameras' pixel noise when a set-point is transferred.
    SetpointNoise,
    /// Each servo leg's per-cycle pixel noise.
    ServoNoise,
    /// An arm's true kinematics off its model (`arm.with_errors`).
    KinematicErrors,
    /// Markers off their model (`grip.with_error`).
    MarkerErrors,
}

impl Purpose {
    /// Every purpose, in the order of their ids.
    pub const ALL: [Purpose; 6] = [
        Purpose::ObjectPoints,
        Purpose::LabNoise,
        Purpose::SetpointNoise,
        Purpose::ServoNoise,
        Purpose::KinematicErrors,
        Purpose::MarkerErrors,
    ];

    /// The purpose's name, for messages.
    pub fn name(self) -> &'static str {
        match self {
            Purpose::ObjectPoints => "object points",
            Purpose::LabNoise => "lab noise",
            Purpose::SetpointNoise => "set-point noise",
            Purpose::ServoNoise => "servo noise",
            Purpose::KinematicErrors => "kinematic errors",
            Purpose::MarkerErrors => "marker errors",
        }
    }

    fn id(self) -> u64 {
        self as u64
    }
}

/// Separates these keys from any other use of `from_seed` with the same
/// leading words.
const TAG: u64 = 0x7667_7261_7370_0001; // "vgrasp", version 1

/// The `index`-th stream of `purpose` under `seed` (module doc).
pub fn stream(seed: u64, purpose: Purpose, index: u64) -> StdRng {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&purpose.id().to_le_bytes());
    key[16..24].copy_from_slice(&index.to_le_bytes());
    key[24..].copy_from_slice(&TAG.to_le_bytes());
    StdRng::from_seed(key)
}

/// A script's (or a trial's) streams: its seed and how many streams of
/// each purpose it has taken.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Streams {
    seed: u64,
    taken: [u64; Purpose::ALL.len()],
}

impl Streams {
    /// The streams of `seed`, none taken yet.
    pub fn new(seed: u64) -> Self {
        Streams { seed, taken: [0; Purpose::ALL.len()] }
    }

    /// The seed the streams are keyed by.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The next stream of `purpose`.
    pub fn next(&mut self, purpose: Purpose) -> StdRng {
        let k = &mut self.taken[purpose.id() as usize];
        let rng = stream(self.seed, purpose, *k);
        *k += 1;
        rng
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    fn first(mut r: StdRng) -> u64 {
        r.random()
    }

    #[test]
    fn purposes_do_not_disturb_each_other() {
        let mut a = Streams::new(7);
        let mut b = Streams::new(7);
        // b takes two extra kinematic-error streams first.
        b.next(Purpose::KinematicErrors);
        b.next(Purpose::KinematicErrors);
        for p in [Purpose::ObjectPoints, Purpose::ServoNoise, Purpose::LabNoise] {
            assert_eq!(first(a.next(p)), first(b.next(p)), "{}", p.name());
        }
        assert_ne!(first(a.next(Purpose::KinematicErrors)), first(b.next(Purpose::KinematicErrors)));
    }

    #[test]
    fn every_key_gives_its_own_stream() {
        let mut seen = std::collections::HashSet::new();
        for seed in 0..4 {
            for p in Purpose::ALL {
                for k in 0..4 {
                    assert!(seen.insert(first(stream(seed, p, k))), "{seed} {} {k}", p.name());
                }
            }
        }
        assert_eq!(first(Streams::new(3).next(Purpose::MarkerErrors)), first(stream(3, Purpose::MarkerErrors, 0)));
    }
}
