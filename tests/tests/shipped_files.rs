//! The calibration files shipped for the simulated cameras are their true
//! poses: `pcs up --calibration-dir crates/sim/calibration` is the same as the default.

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
