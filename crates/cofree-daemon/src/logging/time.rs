//! UTC file names without a date library.

use std::time::Duration;

/// Civil date (year, month 1..=12, day 1..=31) of a day count since 1970-01-01
/// (H. Hinnant's `civil_from_days`).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

/// `cofree-YYYYmmdd-HHMMSS-NNN.mcap` for a time since the Unix epoch (UTC, `NNN`: ms).
pub(crate) fn file_name(since_epoch: Duration) -> String {
    let secs = since_epoch.as_secs() as i64;
    let ms = since_epoch.subsec_millis();
    let (y, mo, d) = civil_from_days(secs.div_euclid(86_400));
    let rem = secs.rem_euclid(86_400);
    format!(
        "cofree-{y:04}{mo:02}{d:02}-{:02}{:02}{:02}-{ms:03}.mcap",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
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
    }
}
