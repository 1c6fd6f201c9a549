//! The Kinect v2 source (`--source kinect2`): a device read through
//! libfreenect2, behind the `kinect2` feature. Without the feature only
//! the refusal exists ([`open`] is never reached then: `open_source`
//! names the missing feature first).
//!
//! What it is not: device listing for `pcs devices` is [`list_devices`]
//! here, called by [`crate::devices`]; the depth-to-points geometry is the
//! transform stage's.

use crate::{AcquireArgs, Source};

/// The camera `--serial` names (or the first), with `--pipeline`.
pub fn open(args: &AcquireArgs) -> anyhow::Result<Box<dyn Source>> {
    args.source.check_built("--source kinect2")?;
    anyhow::bail!("--source kinect2: the Kinect v2 source is not written yet")
}

/// The Kinect v2 cameras libfreenect2 sees.
#[cfg(feature = "kinect2")]
pub fn list_devices() -> anyhow::Result<Vec<crate::devices::DeviceInfo>> {
    anyhow::bail!("libfreenect2: device listing is not written yet")
}
