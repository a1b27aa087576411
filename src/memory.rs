//! How much memory the machine can give, so sizes taken from files and flags are refused with
//! a clear error before an allocation would abort the process.

/// The memory gridtrace may use, in bytes: `GRIDTRACE_MEMORY_AVAILABLE` (bytes) when set, to
/// cap a job below what the machine has (and for the tests), else `MemAvailable` from
/// `/proc/meminfo` (Linux); `None` elsewhere.
pub fn available_bytes() -> Option<u64> {
    if let Some(cap) = std::env::var("GRIDTRACE_MEMORY_AVAILABLE").ok().and_then(|v| v.parse().ok()) {
        return Some(cap);
    }
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// `bytes` in GiB, for messages.
pub fn gib(bytes: u64) -> f64 {
    bytes as f64 / (1u64 << 30) as f64
}
