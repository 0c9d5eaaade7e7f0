//! Receiver-side link accounting: which datagrams of a sender's sequence arrived, which were
//! lost, duplicated, reordered, corrupted or stale.
//!
//! Sequence numbers are `u32` and wrap; the distance of `s` from the newest seen `h` is the
//! signed 32-bit difference `s.wrapping_sub(h) as i32` (serial-number arithmetic, RFC 1982), so a
//! wrap from 0xFFFFFFFF to 0 is one step forward. A 64-entry bitmap behind the newest
//! sequence remembers what arrived:
//! - `d > 0`: newer; the `d - 1` skipped numbers are missing for now;
//! - `d == 0`, or `-64 < d < 0` with its bit set: a duplicate (discarded);
//! - `-64 < d < 0`, bit clear: reordered (arrived late, after a newer one); it fills a gap, so
//!   it is no longer lost; the receiver uses it for statistics but not as the freshest state;
//! - `d <= -64` or `d > 4096`: stale (too old to place, or a jump no link produces); discarded.
//!   The 8th such datagram in a row makes the tracker resynchronize on the new sequence (the peer
//!   restarted) and counts a resync.
//!
//! `lost` = numbers between the first and the newest sequence seen that never arrived (a late
//! arrival is taken off again), so `lost / (lost + received)` is the loss fraction.
//! `corrupted` counts datagrams that failed to decode (CRC, length, magic, version, type).

/// Tracking window (entries behind the newest sequence).
pub const WINDOW: i64 = 64;
/// Largest forward jump accepted as packet loss.
pub const MAX_JUMP: i64 = 4096;
/// Consecutive stale datagrams after which the tracker resynchronizes.
pub const RESYNC_AFTER: u32 = 8;

/// Link counters of one direction (what a receiver saw of its peer's datagrams).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Distinct datagrams that decoded and were accepted (in order or late).
    pub received: u64,
    /// Sequence numbers that never arrived (so far).
    pub lost: u64,
    /// Datagrams seen a second time.
    pub duplicated: u64,
    /// Datagrams that arrived after a newer one.
    pub reordered: u64,
    /// Datagrams that failed to decode.
    pub corrupted: u64,
    /// Datagrams too old (or too far ahead) to place.
    pub stale: u64,
    /// Resynchronizations on a new sequence (peer restart).
    pub resyncs: u64,
}

impl LinkCounters {
    /// `lost / (lost + received)`, 0 before anything arrived.
    pub fn loss_fraction(&self) -> f64 {
        let n = self.lost + self.received;
        if n == 0 {
            0.0
        } else {
            self.lost as f64 / n as f64
        }
    }
}

impl std::fmt::Display for LinkCounters {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "received {} lost {} ({:.2} %) duplicated {} reordered {} corrupted {} stale {} resyncs {}",
            self.received,
            self.lost,
            100.0 * self.loss_fraction(),
            self.duplicated,
            self.reordered,
            self.corrupted,
            self.stale,
            self.resyncs
        )
    }
}

/// What the tracker made of one sequence number.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Arrival {
    /// The first datagram, or newer than every one before: the freshest.
    InOrder,
    /// Older than the newest, not seen before: accepted late.
    Reordered,
    /// Seen before: discard.
    Duplicate,
    /// Cannot be placed: discard.
    Stale,
}

impl Arrival {
    /// True for datagrams the receiver should process (in order or late, not duplicates).
    pub fn accepted(self) -> bool {
        matches!(self, Arrival::InOrder | Arrival::Reordered)
    }
}

/// The receiver-side sequence tracker.
#[derive(Clone, Debug, Default)]
pub struct SeqTracker {
    newest: Option<u32>,
    /// Bit k set: `newest - k` arrived (bit 0 = newest).
    seen: u64,
    stale_run: u32,
    /// Never resynchronize (the peer cannot have restarted: a robot paired with its driver).
    pinned: bool,
    counters: LinkCounters,
}

impl SeqTracker {
    /// A tracker that has seen nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// The counters so far.
    pub fn counters(&self) -> LinkCounters {
        self.counters
    }

    /// The newest sequence seen.
    pub fn newest(&self) -> Option<u32> {
        self.newest
    }

    /// Forget the sequence (a new sender), keeping the counters.
    pub fn restart(&mut self) {
        self.newest = None;
        self.seen = 0;
        self.stale_run = 0;
    }

    /// While pinned, stale datagrams never resynchronize the tracker: a run of forged or
    /// replayed ones cannot move it off the real sender's sequence.
    pub fn set_pinned(&mut self, pinned: bool) {
        self.pinned = pinned;
    }

    /// A datagram that failed to decode.
    pub fn record_corrupt(&mut self) {
        self.counters.corrupted += 1;
    }

    /// Account for a decoded datagram's sequence number.
    pub fn record(&mut self, seq: u32) -> Arrival {
        let c = &mut self.counters;
        let Some(newest) = self.newest else {
            self.newest = Some(seq);
            self.seen = 1;
            c.received += 1;
            return Arrival::InOrder;
        };
        let d = seq.wrapping_sub(newest) as i32 as i64;
        if d > 0 && d <= MAX_JUMP {
            self.stale_run = 0;
            c.lost += (d - 1) as u64;
            self.seen = if d >= 64 { 1 } else { (self.seen << d) | 1 };
            self.newest = Some(seq);
            c.received += 1;
            return Arrival::InOrder;
        }
        if d <= 0 && d > -WINDOW {
            self.stale_run = 0;
            let bit = 1u64 << (-d);
            if self.seen & bit != 0 {
                c.duplicated += 1;
                return Arrival::Duplicate;
            }
            self.seen |= bit;
            c.reordered += 1;
            c.received += 1;
            c.lost = c.lost.saturating_sub(1);
            return Arrival::Reordered;
        }
        self.stale_run += 1;
        if self.stale_run < RESYNC_AFTER || self.pinned {
            c.stale += 1;
            return Arrival::Stale;
        }
        self.stale_run = 0;
        self.newest = Some(seq);
        self.seen = 1;
        c.resyncs += 1;
        c.received += 1;
        Arrival::InOrder
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn in_order_loss_duplicate_reorder() {
        let mut t = SeqTracker::new();
        for s in [10u32, 11, 12] {
            assert_eq!(t.record(s), Arrival::InOrder);
        }
        assert_eq!(t.record(15), Arrival::InOrder); // 13, 14 missing
        assert_eq!(t.counters().lost, 2);
        assert_eq!(t.record(13), Arrival::Reordered);
        assert_eq!(t.counters().lost, 1);
        assert_eq!(t.record(13), Arrival::Duplicate);
        assert_eq!(t.record(15), Arrival::Duplicate);
        assert_eq!(t.record(10), Arrival::Duplicate);
        let c = t.counters();
        assert_eq!((c.received, c.lost, c.duplicated, c.reordered), (5, 1, 3, 1));
        assert!((c.loss_fraction() - 1.0 / 6.0).abs() < 1e-12);
    }

    #[test]
    fn wraps_around() {
        let mut t = SeqTracker::new();
        assert_eq!(t.record(u32::MAX - 1), Arrival::InOrder);
        assert_eq!(t.record(1), Arrival::InOrder); // MAX and 0 missing
        assert_eq!(t.counters().lost, 2);
        assert_eq!(t.record(u32::MAX), Arrival::Reordered);
        assert_eq!(t.record(0), Arrival::Reordered);
        assert_eq!(t.record(u32::MAX), Arrival::Duplicate);
        assert_eq!(t.counters().lost, 0);
        assert_eq!(t.newest(), Some(1));
    }

    #[test]
    fn stale_and_resync() {
        let mut t = SeqTracker::new();
        for s in 1000..1100u32 {
            t.record(s);
        }
        assert_eq!(t.record(1099 - 64), Arrival::Stale);
        assert_eq!(t.record(1099 - 63), Arrival::Duplicate);
        // The peer restarts at 0: stale until the tracker resynchronizes.
        for s in 0..RESYNC_AFTER - 1 {
            assert_eq!(t.record(s), Arrival::Stale);
        }
        assert_eq!(t.record(RESYNC_AFTER - 1), Arrival::InOrder);
        assert_eq!(t.record(RESYNC_AFTER), Arrival::InOrder);
        let c = t.counters();
        assert_eq!(c.resyncs, 1);
        assert_eq!(c.stale, RESYNC_AFTER as u64);
        assert_eq!(c.lost, 0);
    }

    #[test]
    fn big_gaps_clear_the_window() {
        let mut t = SeqTracker::new();
        t.record(0);
        t.record(100);
        assert_eq!(t.counters().lost, 99);
        assert_eq!(t.record(100 - 63), Arrival::Reordered);
        assert_eq!(t.counters().lost, 98);
    }
}
