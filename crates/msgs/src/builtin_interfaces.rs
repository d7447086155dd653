//! `builtin_interfaces`: Time and Duration.

use std::time::{SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

use crate::definition::message;

/// A point in time: seconds and nanoseconds since the Unix epoch (ROS time).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds within the second, below 1e9.
    pub nanosec: u32,
}

impl Time {
    /// The time from nanoseconds since the epoch.
    pub fn from_nanos(nanos: u64) -> Self {
        // ROS time keeps seconds in an int32: saturate rather than wrap past 2038.
        let sec = i32::try_from(nanos / 1_000_000_000).unwrap_or(i32::MAX);
        Self { sec, nanosec: (nanos % 1_000_000_000) as u32 }
    }

    /// Nanoseconds since the epoch (0 for times before it).
    pub fn as_nanos(&self) -> u64 {
        u64::try_from(self.sec).unwrap_or(0) * 1_000_000_000 + u64::from(self.nanosec)
    }

    /// The wall-clock time now.
    pub fn now() -> Self {
        let nanos = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0);
        Self::from_nanos(u64::try_from(nanos).unwrap_or(u64::MAX))
    }

    /// Seconds as a float, for display and arithmetic.
    pub fn as_secs_f64(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }

    /// This time plus `d` (saturating).
    pub fn plus(self, d: std::time::Duration) -> Self {
        Self::from_nanos(self.as_nanos().saturating_add(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)))
    }

    /// Seconds from this time to `later` (negative when `later` is earlier).
    pub fn seconds_until(self, later: Self) -> f64 {
        (later.as_nanos() as i128 - self.as_nanos() as i128) as f64 * 1e-9
    }
}

/// A span of time: seconds and nanoseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Duration {
    /// Whole seconds (negative for negative spans).
    pub sec: i32,
    /// Nanoseconds added to `sec`, below 1e9.
    pub nanosec: u32,
}

impl Duration {
    /// The duration of a `std::time::Duration` (saturating at `i32::MAX` seconds).
    pub fn from_std(d: std::time::Duration) -> Self {
        Self { sec: i32::try_from(d.as_secs()).unwrap_or(i32::MAX), nanosec: d.subsec_nanos() }
    }

    /// The duration of a number of seconds (negative allowed).
    pub fn from_secs_f64(secs: f64) -> Self {
        let whole = secs.floor();
        let nanosec = (((secs - whole) * 1e9).round() as u32).min(999_999_999);
        Self { sec: whole as i32, nanosec }
    }

    /// Seconds as a float.
    pub fn as_secs_f64(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

message!(Time, TIME, "builtin_interfaces/msg/Time", [], "int32 sec\nuint32 nanosec\n");
message!(Duration, DURATION, "builtin_interfaces/msg/Duration", [], "int32 sec\nuint32 nanosec\n");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_and_duration_convert_both_ways() {
        let t = Time::from_nanos(1_700_000_000_123_456_789);
        assert_eq!((t.sec, t.nanosec), (1_700_000_000, 123_456_789));
        assert_eq!(t.as_nanos(), 1_700_000_000_123_456_789);
        let d = Duration::from_secs_f64(-1.25);
        assert_eq!((d.sec, d.nanosec), (-2, 750_000_000));
        assert!((d.as_secs_f64() + 1.25).abs() < 1e-12);
    }

    #[test]
    fn time_arithmetic_carries_the_second_and_saturates() {
        let t = Time { sec: 10, nanosec: 900_000_000 };
        let u = t.plus(std::time::Duration::from_millis(250));
        assert_eq!((u.sec, u.nanosec), (11, 150_000_000));
        assert!((t.seconds_until(u) - 0.25).abs() < 1e-12);
        assert!((u.seconds_until(t) + 0.25).abs() < 1e-12);
        assert_eq!(t.plus(std::time::Duration::MAX).sec, i32::MAX);
    }
}
