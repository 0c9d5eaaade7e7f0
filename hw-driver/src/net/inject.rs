//! Fault injection for tests: drop, duplicate, reorder and corrupt datagrams, seeded and
//! deterministic (the crate's own PRNG). A [`FaultInjector`] sits in one direction of a link:
//! every datagram goes through [`FaultInjector::apply`], which returns what to deliver now.
//!
//! Per datagram, in this order: dropped with probability `drop`; else corrupted (one random
//! bit flipped) with probability `corrupt`; else held back with probability `reorder` and
//! delivered after the next datagram that is delivered (a swap); duplicated (delivered twice)
//! with probability `duplicate`.

use crate::sensors::Rng;

/// Probabilities (each in [0, 1]) and the seed.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct FaultInjection {
    /// Fraction of datagrams dropped.
    pub drop: f64,
    /// Fraction of datagrams delivered twice.
    pub duplicate: f64,
    /// Fraction of datagrams held back and delivered after the next one.
    pub reorder: f64,
    /// Fraction of datagrams with one bit flipped.
    pub corrupt: f64,
    /// PRNG seed.
    pub seed: u64,
}

impl FaultInjection {
    /// No faults.
    pub fn none() -> Self {
        Self::default()
    }

    /// Drop a fraction of the datagrams.
    pub fn dropping(fraction: f64, seed: u64) -> Self {
        FaultInjection { drop: fraction, seed, ..Self::default() }
    }

    /// True when every probability is zero.
    pub fn is_none(&self) -> bool {
        self.drop == 0.0 && self.duplicate == 0.0 && self.reorder == 0.0 && self.corrupt == 0.0
    }

    /// Every probability finite and in [0, 1].
    pub fn validate(&self) -> Result<(), String> {
        for (name, p) in
            [("drop", self.drop), ("duplicate", self.duplicate), ("reorder", self.reorder), ("corrupt", self.corrupt)]
        {
            if !(p.is_finite() && (0.0..=1.0).contains(&p)) {
                return Err(format!("fault injection {name} = {p} must be in [0, 1]"));
            }
        }
        Ok(())
    }
}

/// What an injector did so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct InjectionCounts {
    /// Datagrams offered.
    pub offered: u64,
    /// Dropped.
    pub dropped: u64,
    /// Duplicated.
    pub duplicated: u64,
    /// Held back (reordered).
    pub reordered: u64,
    /// Corrupted.
    pub corrupted: u64,
}

/// One direction's injector.
#[derive(Clone, Debug)]
pub struct FaultInjector {
    cfg: FaultInjection,
    rng: Rng,
    held: Option<Vec<u8>>,
    counts: InjectionCounts,
}

impl FaultInjector {
    /// An injector; errors on probabilities outside [0, 1].
    pub fn new(cfg: FaultInjection) -> Result<Self, String> {
        cfg.validate()?;
        Ok(FaultInjector { rng: Rng::new(cfg.seed), cfg, held: None, counts: InjectionCounts::default() })
    }

    /// The configuration.
    pub fn config(&self) -> &FaultInjection {
        &self.cfg
    }

    /// The counts so far.
    pub fn counts(&self) -> InjectionCounts {
        self.counts
    }

    /// Pass one datagram; `out` receives (in order) the datagrams to deliver now (0 to 3).
    pub fn apply(&mut self, datagram: &[u8], out: &mut Vec<Vec<u8>>) {
        out.clear();
        self.counts.offered += 1;
        if self.cfg.is_none() {
            out.push(datagram.to_vec());
            return;
        }
        if self.rng.uniform() < self.cfg.drop {
            self.counts.dropped += 1;
            return;
        }
        let mut d = datagram.to_vec();
        if !d.is_empty() && self.rng.uniform() < self.cfg.corrupt {
            let bit = (self.rng.next_u64() % (d.len() as u64 * 8)) as usize;
            d[bit / 8] ^= 1 << (bit % 8);
            self.counts.corrupted += 1;
        }
        let dup = self.rng.uniform() < self.cfg.duplicate;
        if self.held.is_none() && self.rng.uniform() < self.cfg.reorder {
            self.counts.reordered += 1;
            if dup {
                self.counts.duplicated += 1;
                out.push(d.clone());
            }
            self.held = Some(d);
            return;
        }
        if dup {
            self.counts.duplicated += 1;
            out.push(d.clone());
        }
        out.push(d);
        if let Some(h) = self.held.take() {
            out.push(h);
        }
    }

    /// Deliver a held datagram, if any (end of a run).
    pub fn flush(&mut self) -> Option<Vec<u8>> {
        self.held.take()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_are_close_to_the_configuration() {
        let cfg = FaultInjection { drop: 0.1, duplicate: 0.05, reorder: 0.05, corrupt: 0.02, seed: 3 };
        let mut inj = FaultInjector::new(cfg).unwrap();
        let mut out = Vec::new();
        let mut delivered = 0usize;
        for k in 0..20_000u32 {
            inj.apply(&k.to_le_bytes(), &mut out);
            delivered += out.len();
        }
        let c = inj.counts();
        let frac = |n: u64| n as f64 / c.offered as f64;
        assert!((frac(c.dropped) - 0.1).abs() < 0.01, "{c:?}");
        assert!((frac(c.duplicated) - 0.9 * 0.05).abs() < 0.01, "{c:?}");
        assert!((frac(c.corrupted) - 0.9 * 0.02).abs() < 0.005, "{c:?}");
        assert!(c.reordered > 500, "{c:?}");
        let held = inj.flush().is_some() as usize;
        assert_eq!((delivered + held) as u64, c.offered - c.dropped + c.duplicated);
        assert!(FaultInjector::new(FaultInjection { drop: 1.5, ..cfg }).is_err());
    }

    #[test]
    fn reorder_swaps_neighbours() {
        let mut inj = FaultInjector::new(FaultInjection { reorder: 1.0, ..Default::default() }).unwrap();
        let mut out = Vec::new();
        inj.apply(&[1], &mut out);
        assert!(out.is_empty());
        inj.apply(&[2], &mut out);
        assert_eq!(out, vec![vec![2], vec![1]]);
    }
}
