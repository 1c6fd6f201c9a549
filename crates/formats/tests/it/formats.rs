//! Round trips through every encoding, files with fields and elements we
//! skip, every error a reader can report, images and deprojection.

use std::path::PathBuf;

use pcs_formats::image::{self, MILLIMETRES_PER_M, TUM_UNITS_PER_M};
use pcs_formats::lzf;
use pcs_formats::pcd::{self, PcdEncoding, PcdError, PcdWriteOptions};
use pcs_formats::ply::{self, PlyEncoding, PlyError, PlyWriteOptions};
use pcs_formats::{
    DeprojectError, Error, ImageError, Intrinsics, Point, PointCloud, depth_to_cloud,
};

/// Awkward values an ascii writer must still reproduce exactly.
const AWKWARD: [f32; 8] = [
    0.1,
    -0.0,
    1e-30,
    1.0e-45, // smallest subnormal
    3.402_823_5e38,
    -123_456.79,
    0.333_333_34,
    7.0,
];

fn organized_cloud(colour: bool) -> PointCloud {
    let (width, height) = (5u32, 3u32);
    let points = (0..width * height)
        .map(|i| {
            let rgb = colour.then_some([i as u8, (i * 7) as u8, 255 - i as u8]);
            if i % 4 == 1 {
                Point::missing(rgb)
            } else {
                let a = AWKWARD[i as usize % AWKWARD.len()];
                Point {
                    x: a,
                    y: -(i as f32) * 0.25,
                    z: 1.0 + i as f32 / 3.0,
                    rgb,
                }
            }
        })
        .collect();
    PointCloud {
        width,
        height,
        points,
    }
}

fn unorganized_cloud(colour: bool) -> PointCloud {
    let points = (0..37u32)
        .map(|i| {
            let f = i as f32;
            let p = Point::new(f.sin() * 3.0, f.cos() * 1e-3, AWKWARD[i as usize % 8]);
            if colour {
                Point {
                    rgb: Some([(i * 13) as u8, (i * 29) as u8, (i * 71) as u8]),
                    ..p
                }
            } else {
                p
            }
        })
        .collect();
    PointCloud::unorganized(points)
}

fn assert_same(a: &PointCloud, b: &PointCloud, what: &str) {
    assert_eq!((a.width, a.height), (b.width, b.height), "{what}: shape");
    assert_eq!(a.points.len(), b.points.len(), "{what}: count");
    for (i, (p, q)) in a.points.iter().zip(&b.points).enumerate() {
        assert!(p.bits_eq(q), "{what}: point {i}: {p:?} != {q:?}");
    }
}

fn without_colour(cloud: &PointCloud) -> PointCloud {
    let mut c = cloud.clone();
    for p in &mut c.points {
        p.rgb = None;
    }
    c
}

#[test]
fn pcd_round_trips_every_encoding_shape_and_colour() {
    for encoding in [
        PcdEncoding::Ascii,
        PcdEncoding::Binary,
        PcdEncoding::BinaryCompressed,
    ] {
        for organized in [true, false] {
            for colour in [true, false] {
                let cloud = if organized {
                    organized_cloud(colour)
                } else {
                    unorganized_cloud(colour)
                };
                let what = format!("{encoding:?} organized={organized} colour={colour}");
                let bytes =
                    pcd::to_bytes(&cloud, &PcdWriteOptions::new(encoding, colour)).expect("writes");
                let back = pcd::from_bytes(&bytes).unwrap_or_else(|e| panic!("{what}: {e}"));
                assert_same(&cloud, &back, &what);
                assert_eq!(back.is_organized(), organized, "{what}");
                assert_eq!(back.has_colour(), colour, "{what}");
                let header = pcd::parse_header(&bytes).unwrap();
                assert_eq!(header.encoding, encoding);
                assert_eq!(header.points, cloud.points.len() as u64);
            }
        }
    }
}

#[test]
fn pcd_without_colour_option_drops_colour() {
    let cloud = organized_cloud(true);
    let bytes = pcd::to_bytes(&cloud, &PcdWriteOptions::new(PcdEncoding::Binary, false)).unwrap();
    assert_same(
        &without_colour(&cloud),
        &pcd::from_bytes(&bytes).unwrap(),
        "dropped",
    );
}

#[test]
fn pcd_writer_refuses_a_cloud_whose_shape_is_wrong() {
    let mut cloud = organized_cloud(false);
    cloud.points.pop();
    let err = pcd::to_bytes(&cloud, &PcdWriteOptions::default()).unwrap_err();
    assert!(err.to_string().contains("14 points"), "{err}");
    assert!(err.to_string().contains("5 × 3"), "{err}");
}

#[test]
fn empty_cloud_round_trips() {
    for encoding in [
        PcdEncoding::Ascii,
        PcdEncoding::Binary,
        PcdEncoding::BinaryCompressed,
    ] {
        let cloud = PointCloud::unorganized(vec![]);
        let bytes = pcd::to_bytes(&cloud, &PcdWriteOptions::new(encoding, true)).unwrap();
        assert_same(&cloud, &pcd::from_bytes(&bytes).unwrap(), "empty");
    }
}

/// Header of a file whose points are: x (F4), _ padding (U1 ×3), y (F8),
/// normal_x (F4), rgba (U4), hist (F4 ×3), z (I2), curvature (F8).
fn rich_header(encoding: &str, points: u32) -> String {
    format!(
        "# a file with fields that are skipped\n\
         VERSION .7\n\
         FIELDS x _ y normal_x rgba hist z curvature\n\
         SIZE 4 1 8 4 4 4 2 8\n\
         TYPE F U F F U F I F\n\
         COUNT 1 3 1 1 1 3 1 1\n\
         WIDTH {points}\n\
         HEIGHT 1\n\
         VIEWPOINT 1 2 3 1 0 0 0\n\
         POINTS {points}\n\
         DATA {encoding}\n"
    )
}

/// (x, y, z, packed rgba) of the rich test points.
fn rich_values(i: u32) -> (f32, f64, i16, u32) {
    (
        i as f32 * 0.5,
        -(i as f64) * 0.25,
        i as i16 * -3,
        0xFF00_0000 | (i * 0x010203),
    )
}

/// The bytes of one rich point's fields, in field order.
fn rich_fields(i: u32) -> Vec<Vec<u8>> {
    let (x, y, z, rgba) = rich_values(i);
    vec![
        x.to_le_bytes().to_vec(),
        vec![0xAA; 3],
        y.to_le_bytes().to_vec(),
        9.5f32.to_le_bytes().to_vec(),
        rgba.to_le_bytes().to_vec(),
        [1.0f32, 2.0, 3.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect(),
        z.to_le_bytes().to_vec(),
        0.125f64.to_le_bytes().to_vec(),
    ]
}

fn check_rich(cloud: &PointCloud, n: u32) {
    assert_eq!(cloud.points.len(), n as usize);
    for i in 0..n {
        let (x, y, z, rgba) = rich_values(i);
        let p = cloud.points[i as usize];
        assert_eq!(p.x, x);
        assert_eq!(p.y, y as f32);
        assert_eq!(p.z, f32::from(z));
        let [b, g, r, _] = rgba.to_le_bytes();
        assert_eq!(p.rgb, Some([r, g, b]), "point {i}");
    }
}

#[test]
fn pcd_skips_other_fields_by_size_type_and_count() {
    let n = 20;
    // binary: point by point.
    let mut binary = rich_header("binary", n).into_bytes();
    for i in 0..n {
        binary.extend(rich_fields(i).concat());
    }
    check_rich(&pcd::from_bytes(&binary).unwrap(), n);
    let header = pcd::parse_header(&binary).unwrap();
    assert_eq!(header.point_size(), 4 + 3 + 8 + 4 + 4 + 12 + 2 + 8);
    assert_eq!(header.viewpoint, [1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0]);
    assert_eq!(header.version.as_deref(), Some(".7"));

    // binary_compressed: field by field.
    let mut soa = Vec::new();
    for field in 0..8 {
        for i in 0..n {
            soa.extend(&rich_fields(i)[field]);
        }
    }
    let block = lzf::compress(&soa);
    let mut compressed = rich_header("binary_compressed", n).into_bytes();
    compressed.extend((block.len() as u32).to_le_bytes());
    compressed.extend((soa.len() as u32).to_le_bytes());
    compressed.extend(&block);
    check_rich(&pcd::from_bytes(&compressed).unwrap(), n);

    // ascii: one line a point, COUNT values per field.
    let mut ascii = rich_header("ascii", n);
    for i in 0..n {
        let (x, y, z, rgba) = rich_values(i);
        ascii.push_str(&format!("{x} 170 170 170 {y} 9.5 {rgba} 1 2 3 {z} 0.125\n"));
    }
    check_rich(&pcd::from_bytes(ascii.as_bytes()).unwrap(), n);
}

#[test]
fn pcd_ascii_reads_pcl_spellings() {
    // PCL writes NaN as "nan" (or "-nan" from glibc), CRLF from Windows
    // tools, and colour either as the packed integer or the float it is.
    let rgb_bits = 0x00_12_34_56u32;
    let as_float = f32::from_bits(rgb_bits);
    let text = format!(
        "VERSION 0.7\r\nFIELDS x y z rgb\r\nSIZE 4 4 4 4\r\nTYPE F F F F\r\nCOUNT 1 1 1 1\r\n\
         WIDTH 2\r\nHEIGHT 2\r\nPOINTS 4\r\nDATA ascii\r\n\
         nan nan nan {rgb_bits}\r\n-nan NaN -nan 0\r\n1 2 3 {as_float:e}\r\n\r\n4.5e-1 5 6 1193046\r\n"
    );
    let cloud = pcd::from_bytes(text.as_bytes()).unwrap();
    assert!(cloud.is_organized());
    assert!(!cloud.points[0].is_valid() && !cloud.points[1].is_valid());
    assert_eq!(cloud.points[0].rgb, Some([0x12, 0x34, 0x56]));
    assert_eq!(
        cloud.points[2],
        Point::with_rgb(1.0, 2.0, 3.0, [0x12, 0x34, 0x56])
    );
    assert_eq!(
        cloud.points[3],
        Point::with_rgb(0.45, 5.0, 6.0, [0x12, 0x34, 0x56])
    );
    assert_eq!(cloud.valid_points().count(), 2);
}

#[test]
fn pcd_old_headers_without_height_count_points() {
    let text = "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nDATA ascii\n1 2 3\n";
    let cloud = pcd::from_bytes(text.as_bytes()).unwrap();
    assert_eq!((cloud.width, cloud.height), (1, 1));
    assert_eq!(cloud.points[0], Point::new(1.0, 2.0, 3.0));
}

fn pcd_err(text: &[u8]) -> PcdError {
    pcd::from_bytes(text).expect_err("must be rejected")
}

const XYZ: &str = "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n";

#[test]
fn pcd_header_errors_name_key_line_and_value() {
    let e = pcd_err(format!("{XYZ}WIDTH 4\nHEIGHT 3\nPOINTS 10\nDATA binary\n").as_bytes());
    assert_eq!(
        e,
        PcdError::PointsMismatch {
            points: 10,
            width: 4,
            height: 3
        }
    );
    assert!(e.to_string().contains("POINTS 10") && e.to_string().contains("4 × 3"));

    let e = pcd_err(b"FIELDS x y z\nSIZE 4 4\nTYPE F F F\nWIDTH 1\nDATA ascii\n");
    assert_eq!(
        e,
        PcdError::FieldCountMismatch {
            line: 2,
            key: "SIZE",
            expected: 3,
            found: 2
        }
    );
    let e = pcd_err(format!("{XYZ}WIDTH many\nDATA ascii\n").as_bytes());
    assert!(
        matches!(&e, PcdError::BadValue { line: 5, key: "WIDTH", value, .. } if value == "many"),
        "{e:?}"
    );
    assert!(e.to_string().contains("line 5") && e.to_string().contains("\"many\""));
    let e = pcd_err(format!("{XYZ}WIDTH 1\nDATA zipped\n").as_bytes());
    assert!(matches!(&e, PcdError::BadValue { key: "DATA", value, .. } if value == "zipped"));
    assert_eq!(
        pcd_err(format!("{XYZ}WIDTH 1\n").as_bytes()),
        PcdError::NoDataLine
    );
    assert_eq!(
        pcd_err(b"FIELDS x y\nSIZE 4 4\nTYPE F F\nWIDTH 1\nDATA ascii\n"),
        PcdError::MissingField { field: "z" }
    );
    assert_eq!(
        pcd_err(b"FIELDS x y z\nSIZE 4 4 3\nTYPE F F F\nWIDTH 1\nDATA ascii\n"),
        PcdError::UnsupportedField {
            field: "z".into(),
            size: 3,
            kind: 'F'
        }
    );
    assert!(matches!(
        pcd_err(b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F Q\nWIDTH 1\nDATA ascii\n"),
        PcdError::BadValue {
            line: 3,
            key: "TYPE",
            ..
        }
    ));
    assert_eq!(
        pcd_err(format!("{XYZ}WIDTH 1\nWIDTH 1\nDATA ascii\n").as_bytes()),
        PcdError::DuplicateKey {
            line: 6,
            key: "WIDTH".into()
        }
    );
    assert_eq!(
        pcd_err(format!("{XYZ}WIDHT 1\nDATA ascii\n").as_bytes()),
        PcdError::UnknownKey {
            line: 5,
            key: "WIDHT".into()
        }
    );
    assert!(matches!(
        pcd_err(b"FIELDS x y z rgb\nSIZE 4 4 4 2\nTYPE F F F U\nWIDTH 1\nDATA ascii\n"),
        PcdError::BadFieldShape { size: 2, .. }
    ));
    assert!(matches!(
        pcd_err(b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 2 1 1\nWIDTH 1\nDATA ascii\n"),
        PcdError::BadFieldShape { count: 2, .. }
    ));
}

#[test]
fn pcd_truncated_binary_names_point_and_offset() {
    let cloud = unorganized_cloud(true);
    let bytes = pcd::to_bytes(&cloud, &PcdWriteOptions::new(PcdEncoding::Binary, true)).unwrap();
    let header = pcd::parse_header(&bytes).unwrap();
    // Cut inside point 10 (16 bytes a point).
    let cut = header.data_offset + 10 * 16 + 5;
    let e = pcd_err(&bytes[..cut]);
    assert_eq!(
        e,
        PcdError::Truncated {
            point: 10,
            points: 37,
            offset: (header.data_offset + 160) as u64,
            point_size: 16,
            file_len: cut,
        }
    );
    assert!(e.to_string().contains("point 10 of 37"), "{e}");
}

#[test]
fn pcd_truncated_or_corrupt_compressed_is_an_error() {
    let cloud = organized_cloud(true);
    let bytes = pcd::to_bytes(
        &cloud,
        &PcdWriteOptions::new(PcdEncoding::BinaryCompressed, true),
    )
    .unwrap();
    let start = pcd::parse_header(&bytes).unwrap().data_offset;
    assert!(matches!(
        pcd_err(&bytes[..start + 5]),
        PcdError::CompressedPrefixTruncated { .. }
    ));
    assert!(matches!(
        pcd_err(&bytes[..bytes.len() - 1]),
        PcdError::CompressedTruncated { .. }
    ));
    let mut wrong_size = bytes.clone();
    wrong_size[start + 4] ^= 1;
    let e = pcd_err(&wrong_size);
    assert!(
        matches!(
            e,
            PcdError::UncompressedSizeMismatch {
                points: 15,
                point_size: 16,
                expected: 240,
                ..
            }
        ),
        "{e:?}"
    );
    // A back-reference before the start of the output.
    let mut corrupt = bytes.clone();
    corrupt[start + 8] = 0xE0 | 0x1F;
    assert!(matches!(pcd_err(&corrupt), PcdError::Lzf { .. }));
}

#[test]
fn pcd_ascii_errors_name_the_line() {
    let head = format!("{XYZ}WIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA ascii\n");
    let e = pcd_err(format!("{head}1 2 3\n4 5\n7 8 9\n").as_bytes());
    assert_eq!(
        e,
        PcdError::AsciiValueCount {
            line: 10,
            point: 1,
            expected: 3,
            found: 2
        }
    );
    let e = pcd_err(format!("{head}1 2 3\n4 five 6\n7 8 9\n").as_bytes());
    assert!(
        matches!(&e, PcdError::AsciiBadValue { line: 10, point: 1, field, value, .. } if field == "y" && value == "five"),
        "{e:?}"
    );
    assert_eq!(
        pcd_err(format!("{head}1 2 3\n").as_bytes()),
        PcdError::AsciiTooFewPoints {
            found: 1,
            declared: 3
        }
    );
    assert_eq!(
        pcd_err(format!("{head}1 2 3\n1 2 3\n1 2 3\n1 2 3\n").as_bytes()),
        PcdError::AsciiTooManyPoints {
            line: 12,
            declared: 3
        }
    );
}

fn temp_path(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("pcs-formats-test-{}-{name}", std::process::id()))
}

#[test]
fn file_errors_name_the_file() {
    let path = temp_path("bad.pcd");
    std::fs::write(&path, format!("{XYZ}WIDTH 2\nPOINTS 3\nDATA binary\n")).unwrap();
    let e = pcd::read(&path).unwrap_err();
    let text = e.to_string();
    assert!(text.contains(&path.display().to_string()), "{text}");
    assert!(text.contains("POINTS 3"), "{text}");
    std::fs::remove_file(&path).unwrap();

    let missing = temp_path("missing.ply");
    let e = ply::read(&missing).unwrap_err();
    assert!(matches!(e, Error::Io { action: "read", .. }));
    assert!(e.to_string().contains("missing.ply"), "{e}");
}

#[test]
fn files_round_trip_through_disk() {
    let cloud = organized_cloud(true);
    let path = temp_path("cloud.pcd");
    pcd::write(
        &path,
        &cloud,
        &PcdWriteOptions::new(PcdEncoding::BinaryCompressed, true),
    )
    .unwrap();
    assert_same(&cloud, &pcd::read(&path).unwrap(), "pcd file");
    assert_eq!(pcd::read_header(&path).unwrap().points, 15);
    std::fs::remove_file(&path).unwrap();

    let cloud = unorganized_cloud(true);
    let path = temp_path("cloud.ply");
    ply::write(
        &path,
        &cloud,
        &PlyWriteOptions::new(PlyEncoding::Ascii, true),
    )
    .unwrap();
    assert_same(&cloud, &ply::read(&path).unwrap(), "ply file");
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn ply_round_trips_ascii_and_binary_with_and_without_colour() {
    for encoding in [PlyEncoding::Ascii, PlyEncoding::BinaryLittleEndian] {
        for colour in [true, false] {
            let cloud = unorganized_cloud(colour);
            let what = format!("{encoding:?} colour={colour}");
            let bytes = ply::to_bytes(&cloud, &PlyWriteOptions::new(encoding, colour));
            let back = ply::from_bytes(&bytes).unwrap_or_else(|e| panic!("{what}: {e}"));
            assert_same(&cloud, &back, &what);
        }
    }
    // Organized clouds lose their shape in PLY but keep every point.
    let cloud = organized_cloud(true);
    let options = PlyWriteOptions::new(PlyEncoding::BinaryLittleEndian, true);
    let back = ply::from_bytes(&ply::to_bytes(&cloud, &options)).unwrap();
    assert_eq!(back.points.len(), 15);
    assert!(
        back.points
            .iter()
            .zip(&cloud.points)
            .all(|(a, b)| a.bits_eq(b))
    );
}

const PLY_ASCII_EXTRAS: &str = "ply
format ascii 1.0
comment made by hand
obj_info nothing
element camera 1
property float fov
element vertex 3
property double x
property double y
property double z
property float nx
property uchar red
property uchar green
property uchar blue
property uchar alpha
property list uchar int ring
element face 2
property list uchar int vertex_indices
property uchar flags
end_header
45
1.5 2.5 3.5 0.1 10 20 30 255 2 7 8
-1 -2 -3 0.2 40 50 60 255 0
0 0 1e3 0.3 70 80 90 128 1 5
3 0 1 2 0
3 2 1 0 1
";

fn expected_extras() -> Vec<Point> {
    vec![
        Point::with_rgb(1.5, 2.5, 3.5, [10, 20, 30]),
        Point::with_rgb(-1.0, -2.0, -3.0, [40, 50, 60]),
        Point::with_rgb(0.0, 0.0, 1000.0, [70, 80, 90]),
    ]
}

#[test]
fn ply_skips_other_properties_lists_and_elements() {
    let cloud = ply::from_bytes(PLY_ASCII_EXTRAS.as_bytes()).unwrap();
    assert_eq!(cloud.points, expected_extras());

    // The same file in binary, both byte orders.
    for big in [false, true] {
        let header = PLY_ASCII_EXTRAS
            .split("end_header\n")
            .next()
            .unwrap()
            .replace(
                "format ascii",
                if big {
                    "format binary_big_endian"
                } else {
                    "format binary_little_endian"
                },
            );
        let mut bytes = format!("{header}end_header\n").into_bytes();
        let f32b = |v: f32| {
            if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            }
        };
        let f64b = |v: f64| {
            if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            }
        };
        let i32b = |v: i32| {
            if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            }
        };
        bytes.extend(f32b(45.0));
        let rings: [&[i32]; 3] = [&[7, 8], &[], &[5]];
        for (p, ring) in expected_extras().iter().zip(rings) {
            bytes.extend(f64b(f64::from(p.x)));
            bytes.extend(f64b(f64::from(p.y)));
            bytes.extend(f64b(f64::from(p.z)));
            bytes.extend(f32b(0.5));
            bytes.extend(p.rgb.unwrap());
            bytes.push(255);
            bytes.push(ring.len() as u8);
            for &r in ring {
                bytes.extend(i32b(r));
            }
        }
        for face in [[0, 1, 2], [2, 1, 0]] {
            bytes.push(3);
            for v in face {
                bytes.extend(i32b(v));
            }
            bytes.push(0);
        }
        let cloud = ply::from_bytes(&bytes).unwrap();
        assert_eq!(cloud.points, expected_extras(), "big endian: {big}");
        // Cut inside the faces: a truncation error naming the face.
        let e = ply::from_bytes(&bytes[..bytes.len() - 3]).unwrap_err();
        assert!(
            matches!(&e, PlyError::Truncated { element, index: 1, .. } if element == "face"),
            "{e:?}"
        );
    }
}

#[test]
fn ply_errors_are_specific() {
    assert_eq!(ply::from_bytes(b"PLY\n").unwrap_err(), PlyError::NotPly);
    assert_eq!(
        ply::from_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\n").unwrap_err(),
        PlyError::NoEndHeader
    );
    assert_eq!(
        ply::from_bytes(b"ply\nformat ascii 1.0\nelement face 0\nend_header\n").unwrap_err(),
        PlyError::NoVertexElement
    );
    let e = ply::from_bytes(
        b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n",
    )
    .unwrap_err();
    assert_eq!(e, PlyError::MissingProperty { property: "z" });
    let e =
        ply::from_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n")
            .unwrap_err();
    assert_eq!(
        e,
        PlyError::UnknownType {
            line: 4,
            value: "quad".into()
        }
    );
    let xyz = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n";
    let e = ply::from_bytes(format!("{xyz}end_header\n1 2 3\n4 x 6\n").as_bytes()).unwrap_err();
    assert!(
        matches!(&e, PlyError::AsciiBadValue { line: 9, index: 1, property, value, .. } if property == "y" && value == "x"),
        "{e:?}"
    );
    let e = ply::from_bytes(format!("{xyz}end_header\n1 2 3\n4 5\n").as_bytes()).unwrap_err();
    assert!(
        matches!(&e, PlyError::AsciiEnded { index: 1, property, .. } if property == "z"),
        "{e:?}"
    );
    let e = ply::from_bytes(
        format!("{xyz}property float red\nproperty uchar green\nproperty uchar blue\nend_header\n")
            .as_bytes(),
    )
    .unwrap_err();
    assert!(matches!(e, PlyError::BadPropertyType { .. }), "{e:?}");
    let e =
        ply::from_bytes(format!("{xyz}property uchar red\nend_header\n").as_bytes()).unwrap_err();
    assert_eq!(
        e,
        PlyError::PartialColour {
            present: "red",
            missing: "green"
        }
    );
    // A huge element count with no data is an error, not an allocation.
    let e = ply::from_bytes(
        b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
    )
    .unwrap_err();
    assert!(matches!(e, PlyError::Truncated { index: 0, .. }), "{e:?}");
}

fn png_bytes(
    width: u32,
    height: u32,
    colour: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Vec<u8> {
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width, height);
    encoder.set_color(colour);
    encoder.set_depth(depth);
    let mut writer = encoder.write_header().unwrap();
    writer.write_image_data(data).unwrap();
    writer.finish().unwrap();
    out
}

fn depth_pattern(width: u32, height: u32) -> Vec<u16> {
    (0..width * height)
        .map(|i| {
            if i % 5 == 0 {
                0
            } else {
                (i * 997 % 60_000) as u16
            }
        })
        .collect()
}

#[test]
fn depth_png_reads_16_bit_and_converts_scale() {
    let (w, h) = (7, 4);
    let depth = depth_pattern(w, h);
    let be: Vec<u8> = depth.iter().flat_map(|d| d.to_be_bytes()).collect();
    let bytes = png_bytes(w, h, png::ColorType::Grayscale, png::BitDepth::Sixteen, &be);
    let raw = image::decode_depth_raw(&bytes).unwrap();
    assert_eq!((raw.width, raw.height), (w, h));
    assert_eq!(raw.depth, depth);
    assert_eq!(image::decode_depth(&bytes, MILLIMETRES_PER_M).unwrap(), raw);
    // TUM: 1/5000 m per unit → mm = round(value / 5).
    let tum = image::decode_depth(&bytes, TUM_UNITS_PER_M).unwrap();
    for (mm, d) in tum.depth.iter().zip(&depth) {
        assert_eq!(u32::from(*mm), (u32::from(*d) * 1000 + 2500) / 5000);
    }
    let small = image::to_millimetres(
        image::DepthImage {
            width: 3,
            height: 1,
            depth: vec![7, 8, 12],
        },
        TUM_UNITS_PER_M,
    )
    .unwrap();
    assert_eq!(small.depth, [1, 2, 2]);
    // Metres at 100 units per metre (cm) overflow u16 mm past 65 m.
    let e = image::to_millimetres(
        image::DepthImage {
            width: 2,
            height: 2,
            depth: vec![1, 2, 3, 7000],
        },
        100.0,
    )
    .unwrap_err();
    assert!(
        matches!(
            e,
            ImageError::DepthOverflow {
                u: 1,
                v: 1,
                raw: 7000,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(matches!(
        image::decode_depth(&bytes, 0.0),
        Err(ImageError::BadDepthScale { .. })
    ));
    // 8-bit grey is not depth.
    let grey = png_bytes(
        2,
        2,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        &[1, 2, 3, 4],
    );
    assert!(matches!(
        image::decode_depth_raw(&grey),
        Err(ImageError::NotDepth { .. })
    ));
}

#[test]
fn colour_png_reads_rgb_rgba_and_grey() {
    let rgb: Vec<u8> = (0..2 * 3 * 3).map(|i| i as u8 * 10).collect();
    let img = image::decode_colour(&png_bytes(
        2,
        3,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &rgb,
    ))
    .unwrap();
    assert_eq!((img.width, img.height), (2, 3));
    assert_eq!(img.pixels[1], [30, 40, 50]);
    let rgba: Vec<u8> = (0..2 * 3 * 4).map(|i| i as u8).collect();
    let img = image::decode_colour(&png_bytes(
        2,
        3,
        png::ColorType::Rgba,
        png::BitDepth::Eight,
        &rgba,
    ))
    .unwrap();
    assert_eq!(img.pixels[1], [4, 5, 6]);
    let img = image::decode_colour(&png_bytes(
        2,
        1,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        &[9, 200],
    ))
    .unwrap();
    assert_eq!(img.pixels, [[9, 9, 9], [200, 200, 200]]);
}

fn tiff_bytes<C: tiff::encoder::colortype::ColorType>(
    compression: tiff::encoder::Compression,
    width: u32,
    height: u32,
    data: &[C::Inner],
) -> Vec<u8>
where
    [C::Inner]: tiff::encoder::TiffValue,
{
    let mut out = std::io::Cursor::new(Vec::new());
    tiff::encoder::TiffEncoder::new(&mut out)
        .unwrap()
        .with_compression(compression)
        .write_image::<C>(width, height, data)
        .unwrap();
    out.into_inner()
}

#[test]
fn depth_and_colour_tiff_uncompressed_and_packbits() {
    use tiff::encoder::{Compression, colortype};
    let (w, h) = (9, 5);
    let depth = depth_pattern(w, h);
    let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i * 31) as u8).collect();
    for compression in [Compression::Uncompressed, Compression::Packbits] {
        let bytes = tiff_bytes::<colortype::Gray16>(compression, w, h, &depth);
        let img = image::decode_depth_raw(&bytes).unwrap();
        assert_eq!((img.width, img.height, &img.depth), (w, h, &depth));
        let bytes = tiff_bytes::<colortype::RGB8>(compression, w, h, &rgb);
        let img = image::decode_colour(&bytes).unwrap();
        assert_eq!((img.width, img.height), (w, h));
        assert_eq!(img.pixels[2], [rgb[6], rgb[7], rgb[8]]);
        // An RGB image is not depth.
        assert!(matches!(
            image::decode_depth_raw(&bytes),
            Err(ImageError::NotDepth { .. })
        ));
    }
}

#[test]
fn image_errors() {
    let e = image::decode_depth_raw(b"GIF89a......").unwrap_err();
    assert!(e.to_string().contains("47 49 46 38"), "{e}");
    assert_eq!(
        image::decode_depth_raw(&[0xFF, 0xD8, 0xFF, 0xE0]).unwrap_err(),
        ImageError::JpegDepth
    );
    assert!(matches!(
        image::decode_colour(&[0xFF, 0xD8, 0xFF, 0xE0, 0, 0]),
        Err(ImageError::Decode { format: "JPEG", .. })
    ));
    // A PNG cut short.
    let be = vec![0u8; 64 * 64 * 2];
    let bytes = png_bytes(
        64,
        64,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &be,
    );
    assert!(matches!(
        image::decode_depth_raw(&bytes[..bytes.len() / 2]),
        Err(ImageError::Decode { format: "PNG", .. })
    ));

    // A depth/colour pair of different sizes names both files and sizes.
    let depth_path = temp_path("depth.png");
    let colour_path = temp_path("colour.png");
    std::fs::write(&depth_path, &bytes).unwrap();
    std::fs::write(
        &colour_path,
        png_bytes(
            2,
            1,
            png::ColorType::Grayscale,
            png::BitDepth::Eight,
            &[1, 2],
        ),
    )
    .unwrap();
    let e = image::read_rgbd(&depth_path, &colour_path, MILLIMETRES_PER_M).unwrap_err();
    let text = e.to_string();
    assert!(matches!(e, Error::SizeMismatch { .. }));
    for part in ["depth.png", "colour.png", "64×64", "2×1"] {
        assert!(text.contains(part), "{part} missing in {text}");
    }
    // Same size (a 16-bit grey PNG as colour is reduced to 8-bit grey).
    assert!(image::read_rgbd(&depth_path, &depth_path, MILLIMETRES_PER_M).is_ok());
    std::fs::remove_file(&depth_path).unwrap();
    std::fs::remove_file(&colour_path).unwrap();
}

const K: Intrinsics = Intrinsics {
    fx: 2.0,
    fy: 4.0,
    cx: 0.5,
    cy: 1.0,
};

#[test]
fn deprojection_follows_the_pinhole_model() {
    // 2 × 3 image, depth in mm, one pixel without a reading.
    let depth = [1000, 2000, 0, 500, 4000, 1000];
    let colour: Vec<[u8; 3]> = (0..6).map(|i| [i, i, i]).collect();
    let cloud = depth_to_cloud(&depth, 2, 3, K, 1000.0, Some(&colour), true).unwrap();
    assert_eq!((cloud.width, cloud.height), (2, 3));
    let close = |p: &Point, x: f32, y: f32, z: f32| {
        (p.x - x).abs() < 1e-6 && (p.y - y).abs() < 1e-6 && (p.z - z).abs() < 1e-6
    };
    // (u, v) = (1, 0), z = 2: x = (1 − 0.5)·2/2, y = (0 − 1)·2/4.
    assert!(
        close(&cloud.points[1], 0.5, -0.5, 2.0),
        "{:?}",
        cloud.points[1]
    );
    // (0, 2), z = 4: x = −0.5·4/2, y = 1·4/4.
    assert!(close(cloud.at(0, 2).unwrap(), -1.0, 1.0, 4.0));
    assert!(!cloud.points[2].is_valid());
    assert_eq!(cloud.points[2].rgb, Some([2, 2, 2]));
    assert_eq!(cloud.points[5].rgb, Some([5, 5, 5]));

    let flat = depth_to_cloud(&depth, 2, 3, K, 1000.0, None, false).unwrap();
    assert_eq!((flat.width, flat.height), (5, 1));
    assert!(flat.points.iter().all(|p| p.is_valid() && p.rgb.is_none()));
    assert!(close(&flat.points[2], 0.125, 0.0, 0.5));

    // TUM units: 5000 per metre.
    let tum = depth_to_cloud(&[5000], 1, 1, K, 5000.0, None, true).unwrap();
    assert!(close(&tum.points[0], -0.25, -0.25, 1.0));
}

#[test]
fn deprojection_rejects_bad_inputs() {
    assert_eq!(
        depth_to_cloud(&[1, 2, 3], 2, 2, K, 1000.0, None, true).unwrap_err(),
        DeprojectError::DepthLength {
            len: 3,
            width: 2,
            height: 2
        }
    );
    assert!(matches!(
        depth_to_cloud(&[1, 2], 2, 1, K, 1000.0, Some(&[[0; 3]]), true),
        Err(DeprojectError::ColourLength { len: 1, .. })
    ));
    assert!(matches!(
        depth_to_cloud(&[1], 1, 1, K, f64::NAN, None, true),
        Err(DeprojectError::BadScale { .. })
    ));
    assert!(matches!(
        depth_to_cloud(&[1], 1, 1, Intrinsics { fx: 0.0, ..K }, 1000.0, None, true),
        Err(DeprojectError::BadIntrinsics { .. })
    ));
    let empty = depth_to_cloud(&[], 0, 0, K, 1000.0, None, true).unwrap();
    assert!(empty.points.is_empty());
}
