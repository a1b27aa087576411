//! A headless wgpu device for the command line and the tests. Embedding applications skip this
//! and hand their own device and queue to [`GpuTracer`](super::GpuTracer).

use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};

/// Fix named in the error when no adapter is found.
const NO_ADAPTER_FIX: &str = "install a Vulkan driver (on Debian/Ubuntu without a GPU: \
     `apt-get install mesa-vulkan-drivers` for the lavapipe software driver)";

/// An instance, adapter, device and queue made without any window.
pub struct GpuContext {
    /// The adapter the device was made on.
    pub adapter: wgpu::Adapter,
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// Adapter name, driver and backend, for `--verbose` and `--stats`.
    pub info: wgpu::AdapterInfo,
    /// The first error no error scope caught, or why the device was lost (see [`fault`]).
    ///
    /// [`fault`]: GpuContext::fault
    fault: Arc<Mutex<Option<String>>>,
}

impl GpuContext {
    /// Picks an adapter (Vulkan first, then any other backend) whose name contains
    /// `adapter_filter` (case-insensitive) when one is given, and opens a device on it with the
    /// adapter's own storage-buffer limits, so the largest scene the hardware can hold fits.
    pub fn new(adapter_filter: Option<&str>) -> Result<GpuContext> {
        pollster::block_on(Self::new_async(adapter_filter))
    }

    async fn new_async(adapter_filter: Option<&str>) -> Result<GpuContext> {
        // Vulkan first: it is the backend lavapipe and most Linux drivers speak. Other
        // backends are only probed when it has no adapter (probing GL prints noise headless).
        let mut adapters = Vec::new();
        for backends in [wgpu::Backends::VULKAN, wgpu::Backends::all() - wgpu::Backends::VULKAN] {
            let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
            desc.backends = backends;
            adapters = wgpu::Instance::new(desc).enumerate_adapters(backends).await;
            if !adapters.is_empty() {
                break;
            }
        }
        let names: Vec<String> = adapters.iter().map(|a| describe(&a.get_info())).collect();
        let adapter = match adapter_filter {
            Some(filter) => {
                let needle = filter.to_lowercase();
                let found = adapters.into_iter().find(|a| a.get_info().name.to_lowercase().contains(&needle));
                found.ok_or_else(|| {
                    let available = if names.is_empty() { "none".to_owned() } else { names.join("; ") };
                    Error::Gpu(format!("no GPU adapter matches '{filter}' (available: {available})"))
                })?
            }
            None => match adapters.into_iter().next() {
                Some(a) => a,
                None => return Err(Error::Gpu(format!("no GPU adapter found: {NO_ADAPTER_FIX}"))),
            },
        };
        let info = adapter.get_info();
        let limits = Self::wanted_limits(&adapter.limits());
        // Timestamp queries time the trace and shade kernels apart, subgroup operations walk
        // rays as packets; each requested only where the adapter has it (without them the
        // tracer still runs: no split, every ray its own walk).
        let features = adapter.features() & (wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::SUBGROUP);
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("gridtrace"),
                required_features: features,
                required_limits: limits,
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await
            .map_err(|e| Error::Gpu(format!("cannot open a device on {}: {e}", describe(&info))))?;
        // wgpu's default handler panics on an error no scope caught; the tracer catches its own,
        // so this is the last net: the error is kept for `fault` (and the command line's exit).
        let fault = Arc::new(Mutex::new(None::<String>));
        let slot = fault.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let line = super::tracer::one_line(&e.to_string());
            slot.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert(line);
        }));
        let slot = fault.clone();
        device.set_device_lost_callback(move |reason, message| {
            // Dropping the device reports it as destroyed: not a fault.
            if reason != wgpu::DeviceLostReason::Destroyed {
                let line = format!("the GPU device was lost ({reason:?}): {}", super::tracer::one_line(&message));
                slot.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert(line);
            }
        });
        Ok(GpuContext { adapter, device, queue, info, fault })
    }

    /// WebGPU's default limits with the buffer-size limits raised to what the adapter offers
    /// (the grid's arrays are the only large things), then lowered wherever the adapter is
    /// below a default, so the request never fails on a limit the tracer does not need.
    pub fn wanted_limits(adapter: &wgpu::Limits) -> wgpu::Limits {
        wgpu::Limits {
            max_storage_buffer_binding_size: adapter.max_storage_buffer_binding_size,
            max_buffer_size: adapter.max_buffer_size,
            ..wgpu::Limits::defaults()
        }
        .or_worse_values_from(adapter)
    }

    /// The first device error that no error scope caught, or why the device was lost, as one
    /// line; `None` while the device is healthy. A render that returned `Ok` is only to be
    /// trusted while this is `None`.
    pub fn fault(&self) -> Option<String> {
        self.fault.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// One line naming the adapter: name, driver and backend.
    pub fn describe(&self) -> String {
        describe(&self.info)
    }
}

fn describe(info: &wgpu::AdapterInfo) -> String {
    let driver =
        if info.driver_info.is_empty() { info.driver.clone() } else { format!("{} {}", info.driver, info.driver_info) };
    format!("{} ({}, {:?})", info.name, driver.trim(), info.backend)
}
