//! UTC file names.

use std::time::Duration;

use time::OffsetDateTime;

/// `cofree-YYYYmmdd-HHMMSS-NNN.mcap` for a time since the Unix epoch (UTC, `NNN`: ms); a
/// time past the calendar's range (year 9999) is named by its seconds instead.
pub(crate) fn file_name(since_epoch: Duration) -> String {
    let t = i128::try_from(since_epoch.as_nanos())
        .ok()
        .and_then(|ns| OffsetDateTime::from_unix_timestamp_nanos(ns).ok());
    match t {
        Some(t) => format!(
            "cofree-{:04}{:02}{:02}-{:02}{:02}{:02}-{:03}.mcap",
            t.year(),
            u8::from(t.month()),
            t.day(),
            t.hour(),
            t.minute(),
            t.second(),
            t.millisecond()
        ),
        None => format!(
            "cofree-{}-{:03}.mcap",
            since_epoch.as_secs(),
            since_epoch.subsec_millis()
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_utc() {
        assert_eq!(
            file_name(Duration::from_millis(0)),
            "cofree-19700101-000000-000.mcap"
        );
        // 2026-12-14T13:45:07.089Z
        assert_eq!(
            file_name(Duration::from_millis(1_797_255_907_089)),
            "cofree-20261214-134507-089.mcap"
        );
        // leap day 2024-02-29T23:59:59.999Z
        assert_eq!(
            file_name(Duration::from_millis(1_709_251_199_999)),
            "cofree-20240229-235959-999.mcap"
        );
        // past year 9999
        assert_eq!(
            file_name(Duration::from_secs(300_000_000_000)),
            "cofree-300000000000-000.mcap"
        );
    }
}
