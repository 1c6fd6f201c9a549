//! `pcs devices`: which device libraries this binary was built with and
//! the cameras each of them sees now (serial, model, firmware where the
//! library tells it), so a deployment file can name them.
//!
//! What it is not: the listing itself is each library's own, in
//! `pcs_acquire::devices`; nothing here opens a camera for frames.

use pcs_acquire::devices::{DeviceInfo, DeviceLibrary, built_in};

/// Prints the report; fails when a built-in library could not be used.
pub fn run() -> anyhow::Result<()> {
    let libraries = built_in();
    let lists: Vec<_> = libraries.iter().map(|l| (*l, (l.list)())).collect();
    let (text, failed) = report(&lists);
    print!("{text}");
    if failed > 0 {
        anyhow::bail!(
            "{failed} of {} device libraries could not be used",
            lists.len()
        );
    }
    Ok(())
}

/// The report's text and how many libraries failed.
fn report(lists: &[(DeviceLibrary, anyhow::Result<Vec<DeviceInfo>>)]) -> (String, usize) {
    use std::fmt::Write;
    let mut text = String::new();
    if lists.is_empty() {
        text.push_str(
            "device libraries: none: build with --features kinect1/kinect2 \
             (cargo build --release --features kinect1,kinect2)\n",
        );
        return (text, 0);
    }
    let names: Vec<String> = lists
        .iter()
        .map(|(l, _)| format!("{} (--source {})", l.library, l.source.name()))
        .collect();
    let _ = writeln!(text, "device libraries: {}", names.join(", "));
    let mut failed = 0;
    for (library, list) in lists {
        match list {
            Err(e) => {
                failed += 1;
                let _ = writeln!(text, "{}: cannot be used: {e:#}", library.library);
            }
            Ok(devices) => {
                let _ = writeln!(
                    text,
                    "{}: {} camera{}",
                    library.library,
                    devices.len(),
                    if devices.len() == 1 { "" } else { "s" }
                );
                for d in devices {
                    let _ = writeln!(
                        text,
                        "  index {}: serial {}, {}, firmware {}",
                        d.index,
                        d.serial,
                        d.model,
                        d.firmware.as_deref().unwrap_or("unknown")
                    );
                }
            }
        }
    }
    (text, failed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use pcs_acquire::SourceKind;

    fn library(source: SourceKind, library: &'static str) -> DeviceLibrary {
        DeviceLibrary {
            source,
            library,
            list: || Ok(Vec::new()),
        }
    }

    #[test]
    fn no_library_says_how_to_build_with_one() {
        let (text, failed) = report(&[]);
        assert_eq!(failed, 0);
        assert!(
            text.contains("none: build with --features kinect1/kinect2"),
            "{text}"
        );
    }

    #[test]
    fn each_library_lists_its_cameras_or_why_it_cannot() {
        let camera = DeviceInfo {
            index: 0,
            serial: "A00364A09178106A".into(),
            model: "Kinect v1".into(),
            firmware: None,
        };
        let lists = [
            (
                library(SourceKind::Kinect2, "libfreenect2"),
                Err(anyhow::anyhow!("libfreenect2.so.0.2: not found")),
            ),
            (
                library(SourceKind::Kinect1, "libfreenect"),
                Ok(vec![camera]),
            ),
        ];
        let (text, failed) = report(&lists);
        assert_eq!(failed, 1);
        assert!(
            text.starts_with(
                "device libraries: libfreenect2 (--source kinect2), libfreenect (--source kinect1)\n"
            ),
            "{text}"
        );
        assert!(
            text.contains("libfreenect2: cannot be used: libfreenect2.so.0.2: not found\n"),
            "{text}"
        );
        assert!(
            text.contains(
                "libfreenect: 1 camera\n  index 0: serial A00364A09178106A, Kinect v1, firmware unknown\n"
            ),
            "{text}"
        );
    }
}
