//! What pcs writes opens in other tools' readers: PCD files (every
//! encoding) read with `pypcd4` and PLY files with `plyfile`, both from
//! PyPI. `.ci/run` installs them in a virtualenv and names its Python in
//! `PCS_INTEROP_PYTHON`; without it this test says loudly that it skipped.

use std::path::Path;
use std::process::Command;

use pcs_formats::{PcdEncoding, PcdWriteOptions, PlyEncoding, PlyWriteOptions, Point, PointCloud};

const READER: &str = r#"
import json, sys
import numpy as np
path = sys.argv[1]
if path.endswith(".pcd"):
    from pypcd4 import PointCloud
    pc = PointCloud.from_path(path)
    xyz = pc.numpy(("x", "y", "z"))
    # PCL packs colour into a float (TYPE F) or an unsigned int (TYPE U).
    rgb = pc.pc_data["rgb"]
    rgb = rgb.view(np.uint32) if rgb.dtype == np.float32 else rgb.astype(np.uint32)
    cols = [[int(c >> 16) & 255, int(c >> 8) & 255, int(c) & 255] for c in rgb]
    shape = [int(pc.metadata.width), int(pc.metadata.height)]
else:
    from plyfile import PlyData
    v = PlyData.read(path)["vertex"]
    xyz = np.stack([v["x"], v["y"], v["z"]], axis=1)
    cols = [[int(r), int(g), int(b)] for r, g, b in zip(v["red"], v["green"], v["blue"])]
    shape = [len(xyz), 1]
pts = [[None if np.isnan(c) else float(c) for c in p] for p in xyz]
print(json.dumps({"shape": shape, "points": pts, "colours": cols}))
"#;

fn cloud() -> PointCloud {
    // Organized 4×3 with two missing points; distinct colours and values
    // that are exact in f32.
    let mut points = Vec::new();
    for v in 0..3u8 {
        for u in 0..4u8 {
            let rgb = [u * 60, v * 100, 200 - u - v];
            if (u + v) % 5 == 4 {
                points.push(Point::missing(Some(rgb)));
            } else {
                points.push(Point::with_rgb(
                    f32::from(u) * 0.25 - 0.5,
                    f32::from(v) * 0.125,
                    1.5 + f32::from(u + v) * 0.0625,
                    rgb,
                ));
            }
        }
    }
    PointCloud {
        width: 4,
        height: 3,
        points,
    }
}

#[test]
fn pcd_and_ply_written_here_read_back_in_python_readers() {
    let Some(python) = std::env::var_os("PCS_INTEROP_PYTHON") else {
        eprintln!(
            "SKIPPED: PCS_INTEROP_PYTHON not set (a Python with pypcd4 and plyfile; .ci/run sets it)"
        );
        return;
    };
    let dir = std::env::temp_dir().join(format!("pcs-interop-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cloud = cloud();
    let mut files = Vec::new();
    for (name, encoding) in [
        ("ascii", PcdEncoding::Ascii),
        ("binary", PcdEncoding::Binary),
        ("binary_compressed", PcdEncoding::BinaryCompressed),
    ] {
        let path = dir.join(format!("{name}.pcd"));
        pcs_formats::pcd::write(
            &path,
            &cloud,
            &PcdWriteOptions {
                encoding,
                colour: true,
            },
        )
        .unwrap();
        files.push(path);
    }
    for (name, encoding) in [
        ("ascii", PlyEncoding::Ascii),
        ("binary", PlyEncoding::BinaryLittleEndian),
    ] {
        let path = dir.join(format!("{name}.ply"));
        pcs_formats::ply::write(
            &path,
            &cloud,
            &PlyWriteOptions {
                encoding,
                colour: true,
            },
        )
        .unwrap();
        files.push(path);
    }
    for path in &files {
        let out = Command::new(&python)
            .arg("-c")
            .arg(READER)
            .arg(path)
            .output()
            .expect("running the Python reader");
        assert!(
            out.status.success(),
            "{} did not open in the Python reader: {}",
            path.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        check(path, &cloud, &String::from_utf8_lossy(&out.stdout));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn check(path: &Path, cloud: &PointCloud, json: &str) {
    // A tiny hand parse keeps serde out of this test's needs: compare the
    // JSON the reader printed with the one we expect.
    let is_ply = path.extension().is_some_and(|e| e == "ply");
    let shape = if is_ply {
        format!("[{}, 1]", cloud.points.len())
    } else {
        format!("[{}, {}]", cloud.width, cloud.height)
    };
    let points: Vec<String> = cloud
        .points
        .iter()
        .map(|p| {
            if p.is_valid() {
                format!(
                    "[{:?}, {:?}, {:?}]",
                    f64::from(p.x),
                    f64::from(p.y),
                    f64::from(p.z)
                )
            } else {
                "[null, null, null]".to_string()
            }
        })
        .collect();
    let colours: Vec<String> = cloud
        .points
        .iter()
        .map(|p| {
            let [r, g, b] = p.rgb.unwrap_or([0, 0, 0]);
            format!("[{r}, {g}, {b}]")
        })
        .collect();
    let expected = format!(
        "{{\"shape\": {shape}, \"points\": [{}], \"colours\": [{}]}}",
        points.join(", "),
        colours.join(", ")
    );
    assert_eq!(json.trim(), expected, "{}", path.display());
}
