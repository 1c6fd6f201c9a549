//! `--cpu-latency-us`: keeping idle CPUs ready for the next frame.
//!
//! Between frames every stage sleeps, and so, mostly, do the CPUs. An idle
//! CPU in a deep sleep state (or a virtual CPU halted in its hypervisor)
//! takes tens of microseconds to milliseconds to wake, and comes back with
//! its caches emptied; each of the three hops of a frame pays that. Linux's
//! PM QoS interface lets a program ask that no CPU sleep deeper than a
//! wake-up latency it names, for as long as it keeps `/dev/cpu_dma_latency`
//! open (the request ends with the process, however it ends). 0 keeps idle
//! CPUs polling: the lowest latency, at the cost of idle cores drawing
//! power as if busy.

use std::io::Write;

use anyhow::Context;

const PM_QOS_DEVICE: &str = "/dev/cpu_dma_latency";

/// The largest latency PM QoS accepts (µs).
pub const MAX_US: u32 = 2_000_000_000;

/// `--cpu-latency-us`, shared by `pcs up` and `pcs bench`.
#[derive(Debug, clap::Args)]
pub struct CpuLatencyArgs {
    /// Hold every CPU's wake-up latency at or below this many µs while
    /// running (PM QoS, `/dev/cpu_dma_latency`; needs write access to it):
    /// idle CPUs stay out of deep sleep, so a woken stage starts at once and
    /// finds its caches warm. 0 = idle CPUs poll (lowest latency, most
    /// power). See docs/PERFORMANCE.md.
    #[arg(long, value_name = "US")]
    pub cpu_latency_us: Option<u32>,
}

impl CpuLatencyArgs {
    /// The request, if one was asked for; held until the result is dropped.
    pub fn hold(&self) -> anyhow::Result<Option<CpuLatencyRequest>> {
        self.cpu_latency_us.map(CpuLatencyRequest::hold).transpose()
    }
}

/// A wake-up latency request, held until dropped.
pub struct CpuLatencyRequest {
    _device: std::fs::File,
}

impl CpuLatencyRequest {
    /// Asks that no CPU take longer than `latency_us` to wake. The error
    /// names the device and what would allow it.
    pub fn hold(latency_us: u32) -> anyhow::Result<CpuLatencyRequest> {
        if latency_us > MAX_US {
            anyhow::bail!("--cpu-latency-us {latency_us}: must be 0–{MAX_US}");
        }
        let mut device = std::fs::OpenOptions::new()
            .write(true)
            .open(PM_QOS_DEVICE)
            .with_context(|| {
                format!(
                    "--cpu-latency-us: opening {PM_QOS_DEVICE} (writable by root; a udev rule \
                     can grant it to the user running pcs)"
                )
            })?;
        // The device takes the value as a native-endian 32-bit integer.
        device
            .write_all(&(latency_us as i32).to_ne_bytes())
            .with_context(|| {
                format!("--cpu-latency-us: writing {latency_us} to {PM_QOS_DEVICE}")
            })?;
        Ok(CpuLatencyRequest { _device: device })
    }
}
