//! What every GPU test shares: a device, or a stated reason why there is none.

use gridtrace::gpu::GpuContext;

/// A device on the first adapter, or None with the reason printed. GPU tests never skip
/// silently, and on CI (`CI=true`) a missing adapter fails them instead.
pub fn context() -> Option<GpuContext> {
    match GpuContext::new(None) {
        Ok(c) => {
            eprintln!("adapter: {}", c.describe());
            Some(c)
        }
        Err(e) if std::env::var("CI").as_deref() == Ok("true") => panic!("CI=true but no GPU adapter: {e}"),
        Err(e) => {
            eprintln!("skipping GPU test: {e}");
            None
        }
    }
}
