//! `pcs-formats` on real captures made by other tools (PCL, Open3D, TUM),
//! kept in `../shared/data/` beside the project (see its README.md). Where
//! that folder is absent every test here says so loudly and passes, so a
//! plain clone still passes its own tests.

use std::collections::BTreeSet;
use std::path::PathBuf;

use pcs_formats::image::{self, MILLIMETRES_PER_M, TUM_UNITS_PER_M};
use pcs_formats::pcd::{self, PcdEncoding};
use pcs_formats::{Intrinsics, PointCloud, depth_to_cloud};

/// The intrinsics PCL's grabber test frame was made with
/// (`pcl_gs_frame0_intrinsics.xml`).
const PCL_FRAME: Intrinsics = Intrinsics {
    fx: 525.0,
    fy: 525.0,
    cx: 320.0,
    cy: 240.0,
};

/// Open3D's `camera_primesense.json`, for the Redwood frame.
const PRIMESENSE: Intrinsics = Intrinsics {
    fx: 525.0,
    fy: 525.0,
    cx: 319.5,
    cy: 239.5,
};

#[test]
fn every_pcd_reads_with_the_point_count_its_header_declares() {
    let Some(dir) = pcs_tests::shared_data_dir() else {
        return;
    };
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "pcd"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no .pcd files in {}", dir.display());
    let mut encodings = BTreeSet::new();
    for path in &files {
        let header = pcd::read_header(path).unwrap_or_else(|e| panic!("{e}"));
        let cloud = pcd::read(path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            cloud.points.len() as u64,
            header.points,
            "{}",
            path.display()
        );
        assert_eq!(
            (cloud.width, cloud.height),
            (header.width, header.height),
            "{}",
            path.display()
        );
        assert!(
            cloud.valid_points().count() > 0,
            "{}: no finite point",
            path.display()
        );
        eprintln!(
            "{}: {} points ({}×{}), {}, {} valid, colour {}",
            path.file_name().unwrap().to_string_lossy(),
            cloud.points.len(),
            cloud.width,
            cloud.height,
            header.encoding.keyword(),
            cloud.valid_points().count(),
            cloud.has_colour()
        );
        encodings.insert(header.encoding.keyword());
    }
    for encoding in [
        PcdEncoding::Ascii,
        PcdEncoding::Binary,
        PcdEncoding::BinaryCompressed,
    ] {
        assert!(
            encodings.contains(encoding.keyword()),
            "no {} file among {encodings:?}",
            encoding.keyword()
        );
    }
}

/// Three values as the file's text says them, read as f32.
fn f32s(text: &str) -> [f32; 3] {
    let v: Vec<f32> = text.split(' ').map(|t| t.parse().unwrap()).collect();
    [v[0], v[1], v[2]]
}

#[test]
fn pcd_fields_other_than_xyz_rgb_are_skipped_correctly() {
    let Some(dir) = pcs_tests::shared_data_dir() else {
        return;
    };
    // First data lines of the ascii files (x y z normal_x normal_y normal_z
    // curvature): reading x y z right means the other four were skipped.
    let bunny = pcd::read(dir.join("pcl_bun0.pcd")).unwrap();
    assert_eq!(bunny.points.len(), 397);
    let p = bunny.points[0];
    assert_eq!([p.x, p.y, p.z], f32s("0.0054215998 0.11349 0.040748999"));
    assert!(!bunny.has_colour());
    let plane = pcd::read(dir.join("pcl_sac_plane_test.pcd")).unwrap();
    assert_eq!(plane.points.len(), 3283);
    let p = plane.points[0];
    assert_eq!([p.x, p.y, p.z], f32s("1.068 0.094720997 -0.016231"));

    // Binary x y z rgb + normals + curvature (32 bytes a point): a dominant
    // floor plane, so most points lie in a band; every point is finite.
    let fragment = pcd::read(dir.join("o3d_fragment.pcd")).unwrap();
    assert_eq!(fragment.points.len(), 113_662);
    assert!(fragment.points.iter().all(|p| p.is_valid()));
    assert!(fragment.has_colour());
    let extent = |f: fn(&pcs_formats::Point) -> f32| {
        let (lo, hi) = fragment
            .points
            .iter()
            .map(f)
            .fold((f32::MAX, f32::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
        hi - lo
    };
    // An indoor scan in metres: a few metres across, not garbage floats.
    for (axis, e) in [
        ("x", extent(|p| p.x)),
        ("y", extent(|p| p.y)),
        ("z", extent(|p| p.z)),
    ] {
        assert!(e > 0.5 && e < 20.0, "o3d_fragment {axis} extent {e} m");
    }
    // Colours vary (a mis-skipped field would give constant or noise bytes).
    let distinct: BTreeSet<[u8; 3]> = fragment.points.iter().filter_map(|p| p.rgb).collect();
    assert!(distinct.len() > 100, "{} distinct colours", distinct.len());
}

#[test]
fn pcl_grabber_frame_deprojects_to_pcls_own_cloud_bit_for_bit() {
    let Some(dir) = pcs_tests::shared_data_dir() else {
        return;
    };
    let (depth, colour) = image::read_rgbd(
        dir.join("pcl_gs_frame0_depth.tiff"),
        dir.join("pcl_gs_frame0_rgb.tiff"),
        MILLIMETRES_PER_M,
    )
    .unwrap();
    assert_eq!((depth.width, depth.height), (640, 480));
    let pcl = pcd::read(dir.join("pcl_gs_frame0.pcd")).unwrap();
    assert_eq!((pcl.width, pcl.height), (640, 480));

    let ours = depth_to_cloud(
        &depth.depth,
        depth.width,
        depth.height,
        PCL_FRAME,
        MILLIMETRES_PER_M,
        Some(&colour.pixels),
        true,
    )
    .unwrap();
    assert_eq!((ours.width, ours.height), (640, 480));

    let mut valid = 0;
    for (i, ((a, b), &d)) in ours
        .points
        .iter()
        .zip(&pcl.points)
        .zip(&depth.depth)
        .enumerate()
    {
        let (u, v) = (i % 640, i / 640);
        // NaN exactly where the depth image has no reading.
        assert_eq!(b.is_valid(), d != 0, "PCL point ({u}, {v}), depth {d}");
        assert_eq!(a.is_valid(), d != 0, "our point ({u}, {v}), depth {d}");
        // Colour: the registered RGB TIFF is PCL's rgba field.
        assert_eq!(a.rgb, b.rgb, "colour at ({u}, {v})");
        if d == 0 {
            continue;
        }
        valid += 1;
        for (axis, x, y) in [("x", a.x, b.x), ("y", a.y, b.y), ("z", a.z, b.z)] {
            assert!((x - y).abs() <= 1e-6, "({u}, {v}) {axis}: ours {x} PCL {y}");
            // PCL's f32 arithmetic, reproduced: identical bits.
            assert_eq!(
                x.to_bits(),
                y.to_bits(),
                "({u}, {v}) {axis}: ours {x} PCL {y}"
            );
        }
    }
    assert_eq!(valid, 271_575, "valid pixels of PCL's frame");
    eprintln!("pcl_gs_frame0: {valid} valid points identical to PCL's, NaN at the other 35625");

    // Unorganized: the same points without the holes.
    let flat = depth_to_cloud(
        &depth.depth,
        640,
        480,
        PCL_FRAME,
        MILLIMETRES_PER_M,
        None,
        false,
    )
    .unwrap();
    assert_eq!(flat.points.len(), valid);
    assert!(!flat.is_organized());
}

fn median_valid_m(depth_mm: &[u16]) -> f64 {
    let mut valid: Vec<u16> = depth_mm.iter().copied().filter(|&d| d != 0).collect();
    assert!(!valid.is_empty());
    valid.sort_unstable();
    f64::from(valid[valid.len() / 2]) / 1000.0
}

#[test]
fn tum_and_redwood_depth_read_with_plausible_values_and_matching_colour() {
    let Some(dir) = pcs_tests::shared_data_dir() else {
        return;
    };
    for (depth_file, colour_file, units_per_m) in [
        ("tum_depth.png", "tum_color.png", TUM_UNITS_PER_M),
        (
            "o3d_redwood_depth_00000.png",
            "o3d_redwood_color_00000.jpg",
            MILLIMETRES_PER_M,
        ),
    ] {
        let (depth, colour) =
            image::read_rgbd(dir.join(depth_file), dir.join(colour_file), units_per_m)
                .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((depth.width, depth.height), (640, 480), "{depth_file}");
        assert_eq!((colour.width, colour.height), (640, 480), "{colour_file}");
        let median = median_valid_m(&depth.depth);
        let valid = depth.depth.iter().filter(|&&d| d != 0).count();
        eprintln!("{depth_file}: median depth {median:.3} m over {valid} valid pixels");
        assert!(
            (0.5..5.0).contains(&median),
            "{depth_file}: median {median} m"
        );
        assert!(
            valid > 640 * 480 / 2,
            "{depth_file}: only {valid} valid pixels"
        );
        // Not a flat image: the colour has real content.
        let distinct: BTreeSet<[u8; 3]> = colour.pixels.iter().copied().collect();
        assert!(
            distinct.len() > 1000,
            "{colour_file}: {} colours",
            distinct.len()
        );

        // Deprojecting the raw values at their own scale equals deprojecting
        // the millimetres to within the 1 mm rounding of the conversion.
        let raw = image::read_depth_raw(dir.join(depth_file)).unwrap();
        let from_raw =
            depth_to_cloud(&raw.depth, 640, 480, PRIMESENSE, units_per_m, None, true).unwrap();
        let from_mm = depth_to_cloud(
            &depth.depth,
            640,
            480,
            PRIMESENSE,
            MILLIMETRES_PER_M,
            None,
            true,
        )
        .unwrap();
        for (a, b) in from_raw.points.iter().zip(&from_mm.points) {
            if a.is_valid() && b.is_valid() {
                assert!((a.z - b.z).abs() <= 0.0005 + 1e-6, "{a:?} vs {b:?}");
            }
        }
    }
}

#[test]
fn written_clouds_read_back_from_real_data() {
    let Some(dir) = pcs_tests::shared_data_dir() else {
        return;
    };
    // The real organized frame through every encoding and back.
    let pcl = pcd::read(dir.join("pcl_gs_frame0.pcd")).unwrap();
    for encoding in [
        PcdEncoding::Ascii,
        PcdEncoding::Binary,
        PcdEncoding::BinaryCompressed,
    ] {
        let bytes = pcd::to_bytes(&pcl, &pcd::PcdWriteOptions::new(encoding, true)).unwrap();
        let back: PointCloud = pcd::from_bytes(&bytes).unwrap();
        assert_eq!((back.width, back.height), (640, 480));
        assert!(
            back.points
                .iter()
                .zip(&pcl.points)
                .all(|(a, b)| a.bits_eq(b)),
            "{encoding:?}"
        );
    }
}
