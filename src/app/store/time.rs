//! Instants as the store keeps them (Unix milliseconds) and as the API shows them (RFC 3339).

use jiff::Timestamp;

/// Milliseconds since the Unix epoch.
pub fn now_millis() -> i64 {
    Timestamp::now().as_millisecond()
}

/// `2024-05-01T12:34:56.789Z` for Unix milliseconds (UTC, always three decimals). An instant
/// beyond the years ±9999 (only a damaged row holds one) shows as the nearest one within.
pub fn rfc3339(millis: i64) -> String {
    let instant =
        Timestamp::from_millisecond(millis).unwrap_or(if millis < 0 { Timestamp::MIN } else { Timestamp::MAX });
    format!("{instant:.3}")
}
