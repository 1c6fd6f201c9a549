//! Files shipped for others to install are what they claim: the
//! calibration files of the simulated cameras are their true poses (`pcs
//! up --calibration-dir crates/sim/calibration` is the same as the
//! default), and the field PC's systemd unit and udev rules (`deploy/`)
//! start real `pcs up` options as the group the rules give the devices to.

use std::path::Path;

#[test]
fn shipped_simulated_calibrations_are_the_true_poses() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../crates/sim/calibration");
    for camera in 1..=4u16 {
        let path = dir.join(format!("camera{camera}.toml"));
        let shipped = pcs_geometry::CalibrationFile::load(&path).expect("shipped file parses");
        let truth = pcs_acquire::simulated_calibration(camera).unwrap();
        assert_eq!(shipped.intrinsics, truth.intrinsics, "{}", path.display());
        let (a, b) = (shipped.pose().unwrap(), truth.pose().unwrap());
        assert!(
            (a.position_mm() - b.position_mm()).norm() < 1e-6,
            "{}: position",
            path.display()
        );
        assert!(
            (a.rotation().matrix() - b.rotation().matrix()).abs().max() < 1e-12,
            "{}: rotation",
            path.display()
        );
    }
}

fn deploy_file(name: &str) -> (std::path::PathBuf, String) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../deploy")
        .join(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (path, text)
}

/// `KEY=value` lines of a unit file's section-less view (keys may repeat).
fn unit_values<'a>(unit: &'a str, key: &str) -> Vec<&'a str> {
    unit.lines()
        .filter_map(|l| l.strip_prefix(key)?.strip_prefix('='))
        .collect()
}

#[test]
fn the_systemd_unit_starts_pcs_up_with_real_options_as_the_udev_rules_group() {
    let (path, unit) = deploy_file("pcs.service");
    let [exec] = unit_values(&unit, "ExecStart")[..] else {
        panic!("{}: one ExecStart", path.display());
    };
    let words: Vec<&str> = exec.split_whitespace().collect();
    assert_eq!(&words[..2], ["/usr/local/bin/pcs", "up"], "{exec}");
    assert_eq!(
        words.windows(2).find(|w| w[0] == "--config").map(|w| w[1]),
        Some("/etc/pcs/field.toml"),
        "{exec}"
    );
    // Every option it gives is one `pcs up` has.
    let help = std::process::Command::new(pcs_tests::pcs_bin())
        .args(["up", "--help"])
        .output()
        .expect("pcs up --help");
    let help = String::from_utf8_lossy(&help.stdout);
    for option in words.iter().filter(|w| w.starts_with("--")) {
        assert!(
            help.contains(&format!("{option} ")) || help.contains(&format!("{option}\n")),
            "{option} of ExecStart is not an option of pcs up:\n{help}"
        );
    }
    assert_eq!(unit_values(&unit, "Restart"), ["always"]);
    let [user] = unit_values(&unit, "User")[..] else {
        panic!("{}: one User", path.display());
    };
    assert_ne!(user, "root");
    let [group] = unit_values(&unit, "Group")[..] else {
        panic!("{}: one Group", path.display());
    };

    // The udev rules give that group the Kinect v2's USB devices and PM QoS.
    let (_, rules) = deploy_file("90-pcs.rules");
    let rules: Vec<&str> = rules
        .lines()
        .filter(|l| !l.trim_start().starts_with('#') && !l.trim().is_empty())
        .collect();
    for needed in [
        "ATTR{idProduct}==\"02c4\"",
        "ATTR{idProduct}==\"02d8\"",
        "KERNEL==\"cpu_dma_latency\"",
    ] {
        let rule = rules
            .iter()
            .find(|r| r.contains(needed))
            .unwrap_or_else(|| panic!("no rule with {needed}"));
        assert!(rule.contains(&format!("GROUP=\"{group}\"")), "{rule}");
        assert!(rule.contains("MODE=\"0660\""), "{rule}");
        if needed.contains("idProduct") {
            assert!(rule.contains("ATTR{idVendor}==\"045e\""), "{rule}");
        }
    }

    // systemd's own check, where systemd is installed, with ExecStart at
    // the pcs just built (the unit names where the guide installs it).
    let Ok(analyze) = std::process::Command::new("systemd-analyze")
        .arg("--version")
        .output()
    else {
        eprintln!("SKIPPED systemd-analyze verify: no systemd-analyze here");
        return;
    };
    assert!(analyze.status.success());
    let dir = std::env::temp_dir().join(format!("pcs-unit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let copy = dir.join("pcs.service");
    let bin = pcs_tests::pcs_bin();
    std::fs::write(
        &copy,
        unit.replace("/usr/local/bin/pcs", bin.to_str().unwrap()),
    )
    .unwrap();
    let out = std::process::Command::new("systemd-analyze")
        .arg("verify")
        .arg(&copy)
        .output()
        .unwrap();
    let said =
        String::from_utf8_lossy(&out.stderr).into_owned() + &String::from_utf8_lossy(&out.stdout);
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        out.status.success() && !said.contains("pcs.service"),
        "{said}"
    );
}
