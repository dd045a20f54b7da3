//! Wall-clock timestamps: milliseconds since the Unix epoch, shown as RFC 3339 UTC
//! (formatted by `jiff`).

use std::time::{SystemTime, UNIX_EPOCH};

/// Now, in milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_millis()).unwrap_or(i64::MAX))
}

/// `2026-12-13T19:03:41.123Z`: RFC 3339 in UTC with milliseconds. Instants outside
/// the years 0000-9999 (which RFC 3339 cannot write) are clamped to that range.
pub fn rfc3339(ms: i64) -> String {
    // 0000-01-01T00:00:00Z and the last millisecond jiff represents (year 9999).
    const FIRST_MS: i64 = -62_167_219_200_000;
    let last_ms = jiff::Timestamp::MAX.as_millisecond();
    let t = jiff::Timestamp::from_millisecond(ms.clamp(FIRST_MS, last_ms))
        .unwrap_or(jiff::Timestamp::UNIX_EPOCH);
    format!("{t:.3}")
}

#[cfg(test)]
mod tests {
    use super::rfc3339;

    #[test]
    fn known_instants() {
        assert_eq!(rfc3339(0), "1970-01-01T00:00:00.000Z");
        // 2000-02-29 (a leap day of a century leap year) 12:34:56.789 UTC.
        assert_eq!(rfc3339(951_827_696_789), "2000-02-29T12:34:56.789Z");
        assert_eq!(rfc3339(1_796_929_421_000), "2026-12-10T19:03:41.000Z");
        assert_eq!(rfc3339(-1), "1969-12-31T23:59:59.999Z");
    }

    /// Hardening item 10: every instant, however far off, is valid RFC 3339 (a
    /// four-digit year); the hand-written formatter wrote `10000-01-01T...`,
    /// `-001-12-31T...` or `292278994-08-17T...` for such instants (which only a
    /// corrupt database could hold: timestamps come from the clock).
    #[test]
    fn far_instants_stay_rfc3339() {
        for ms in [i64::MIN, -62_167_219_200_001, 253_402_300_800_000, i64::MAX] {
            let s = rfc3339(ms);
            assert_eq!(s.len(), "0000-01-01T00:00:00.000Z".len(), "{ms}: {s}");
            assert!(s.parse::<jiff::Timestamp>().is_ok(), "{ms}: {s}");
        }
    }
}
