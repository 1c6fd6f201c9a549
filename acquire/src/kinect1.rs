//! The Kinect v1 source (`--source kinect1`): a device read through
//! libfreenect, behind the `kinect1` feature. Without the feature only
//! the refusal exists.
//!
//! What it is not: the depth-to-points geometry is the transform stage's.

use crate::{AcquireArgs, Source};

/// The camera `--index` names (default 0).
pub fn open(args: &AcquireArgs) -> anyhow::Result<Box<dyn Source>> {
    args.source.check_built("--source kinect1")?;
    anyhow::bail!("--source kinect1: the Kinect v1 source is not written yet")
}

/// The Kinect v1 cameras libfreenect sees.
#[cfg(feature = "kinect1")]
pub fn list_devices() -> anyhow::Result<Vec<crate::devices::DeviceInfo>> {
    anyhow::bail!("libfreenect: device listing is not written yet")
}
