//! Rate-limited warnings: one line per key and interval, with the number held back.

use std::collections::BTreeMap;

/// At most one warning line per key and `interval`, each with the number of those not shown.
#[derive(Clone, Debug, Default)]
pub struct WarnLimiter {
    interval: f64,
    keys: BTreeMap<&'static str, (f64, u64)>,
}

impl WarnLimiter {
    /// A limiter with `interval` s between the lines of one key.
    pub fn new(interval: f64) -> WarnLimiter {
        WarnLimiter {
            interval,
            keys: BTreeMap::new(),
        }
    }

    /// At time `now` (s): `Some(n)` when a line for `key` may be written now (`n` occurrences
    /// were held back since the last line), `None` when it is held back (and counted).
    pub fn allow(&mut self, key: &'static str, now: f64) -> Option<u64> {
        let e = self.keys.entry(key).or_insert((f64::NEG_INFINITY, 0));
        if now - e.0 >= self.interval {
            let held = e.1;
            *e = (now, 0);
            Some(held)
        } else {
            e.1 += 1;
            None
        }
    }

    /// Every key with occurrences held back, and their number (and forgets them).
    pub fn take_held(&mut self) -> Vec<(&'static str, u64)> {
        let out = self
            .keys
            .iter()
            .filter(|(_, e)| e.1 > 0)
            .map(|(k, e)| (*k, e.1))
            .collect();
        for e in self.keys.values_mut() {
            e.1 = 0;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warnings_are_limited_per_key_with_a_count() {
        let mut w = WarnLimiter::new(1.0);
        // 10,000 rejections of one kind in 3 s and a few of another: 3 + 1 lines
        let mut lines = Vec::new();
        for i in 0..10_000 {
            let t = 10.0 + 3.0 * i as f64 / 10_000.0;
            if let Some(n) = w.allow("bad_magic", t) {
                lines.push(("bad_magic", n));
            }
            if i % 1000 == 0
                && let Some(n) = w.allow("stale", t)
            {
                lines.push(("stale", n));
            }
        }
        let magic: Vec<u64> = lines
            .iter()
            .filter(|l| l.0 == "bad_magic")
            .map(|l| l.1)
            .collect();
        assert_eq!(magic.len(), 3, "{lines:?}");
        assert_eq!(magic[0], 0);
        assert!(magic[1] > 3000 && magic[2] > 3000);
        assert_eq!(lines.iter().filter(|l| l.0 == "stale").count(), 3);
        // what was held back at the end is reported once
        let held = w.take_held();
        let total: u64 = magic.iter().sum::<u64>()
            + magic.len() as u64
            + held.iter().find(|h| h.0 == "bad_magic").map_or(0, |h| h.1);
        assert_eq!(total, 10_000);
        assert!(w.take_held().is_empty());
    }
}
