//! What `pcs devices` shows: the device libraries this build has and the
//! cameras each sees. One listing function per library, behind its
//! feature (`kinect1::list_devices`, `kinect2::list_devices`); this module
//! only collects them.
//!
//! What it is not: no opening of a device for frames (the sources do
//! that), and no printing (the `pcs` binary formats the lists).

use crate::SourceKind;

/// One camera a device library sees.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DeviceInfo {
    /// Its position in the library's list (what `--index` takes for a
    /// Kinect v1).
    pub index: u32,
    /// The serial number (what `--serial` takes for a Kinect v2).
    pub serial: String,
    /// What the library says the device is.
    pub model: String,
    /// Firmware version, where the library tells it.
    pub firmware: Option<String>,
}

/// A device library this build was made with.
#[derive(Clone, Copy, Debug)]
pub struct DeviceLibrary {
    /// The source that reads its devices.
    pub source: SourceKind,
    /// The library's name (`libfreenect`, `libfreenect2`).
    pub library: &'static str,
    /// The cameras it sees now; `Err` when the library cannot be used
    /// (not installed, no USB access).
    pub list: fn() -> anyhow::Result<Vec<DeviceInfo>>,
}

/// The device libraries built in, in `--source` order; empty without the
/// `kinect1` and `kinect2` features.
pub fn built_in() -> Vec<DeviceLibrary> {
    vec![
        #[cfg(feature = "kinect2")]
        DeviceLibrary {
            source: SourceKind::Kinect2,
            library: "libfreenect2",
            list: crate::kinect2::list_devices,
        },
        #[cfg(feature = "kinect1")]
        DeviceLibrary {
            source: SourceKind::Kinect1,
            library: "libfreenect",
            list: crate::kinect1::list_devices,
        },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_built_in_libraries_are_those_of_the_features() {
        let sources: Vec<SourceKind> = built_in().iter().map(|l| l.source).collect();
        for kind in [SourceKind::Kinect2, SourceKind::Kinect1] {
            assert_eq!(sources.contains(&kind), kind.is_built(), "{kind:?}");
        }
        for kind in [SourceKind::Sim, SourceKind::Replay, SourceKind::Images] {
            assert!(!sources.contains(&kind) && kind.is_built());
        }
    }
}
