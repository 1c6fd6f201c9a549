//! The readers never panic: random bytes and mutated valid files give
//! `Ok` or an error, nothing else.

use pcs_formats::pcd::{self, PcdEncoding, PcdWriteOptions};
use pcs_formats::ply::{self, PlyEncoding, PlyWriteOptions};
use pcs_formats::{Point, PointCloud, image, lzf};
use proptest::prelude::*;

fn valid_files() -> Vec<Vec<u8>> {
    let organized = PointCloud {
        width: 4,
        height: 3,
        points: (0..12)
            .map(|i| {
                if i % 3 == 0 {
                    Point::missing(Some([1, 2, 3]))
                } else {
                    Point::with_rgb(i as f32, -(i as f32), 0.5, [i as u8, 7, 9])
                }
            })
            .collect(),
    };
    let mut files = Vec::new();
    for encoding in [
        PcdEncoding::Ascii,
        PcdEncoding::Binary,
        PcdEncoding::BinaryCompressed,
    ] {
        for colour in [false, true] {
            files.push(pcd::to_bytes(&organized, &PcdWriteOptions::new(encoding, colour)).unwrap());
        }
    }
    for encoding in [PlyEncoding::Ascii, PlyEncoding::BinaryLittleEndian] {
        files.push(ply::to_bytes(
            &organized,
            &PlyWriteOptions::new(encoding, true),
        ));
    }
    files.push(
        b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
          property float z\nproperty list uchar int l\nelement face 1\n\
          property list uchar int vertex_indices\nend_header\n1 2 3 2 5 6\n4 5 6 0\n3 0 1 1\n"
            .to_vec(),
    );
    files
}

fn valid_images() -> Vec<Vec<u8>> {
    let (w, h) = (13u32, 7u32);
    let depth: Vec<u16> = (0..w * h).map(|i| (i * 611 % 9000) as u16).collect();
    let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i * 37) as u8).collect();
    let mut png_out = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut png_out, w, h);
        encoder.set_color(png::ColorType::Grayscale);
        encoder.set_depth(png::BitDepth::Sixteen);
        let mut writer = encoder.write_header().unwrap();
        let be: Vec<u8> = depth.iter().flat_map(|d| d.to_be_bytes()).collect();
        writer.write_image_data(&be).unwrap();
    }
    let mut images = vec![png_out];
    use tiff::encoder::{Compression, TiffEncoder, colortype};
    for compression in [Compression::Uncompressed, Compression::Packbits] {
        let mut out = std::io::Cursor::new(Vec::new());
        TiffEncoder::new(&mut out)
            .unwrap()
            .with_compression(compression)
            .write_image::<colortype::Gray16>(w, h, &depth)
            .unwrap();
        images.push(out.into_inner());
        let mut out = std::io::Cursor::new(Vec::new());
        TiffEncoder::new(&mut out)
            .unwrap()
            .with_compression(compression)
            .write_image::<colortype::RGB8>(w, h, &rgb)
            .unwrap();
        images.push(out.into_inner());
    }
    images
}

/// Feeds bytes to every reader; only a panic fails (proptest reports it).
fn read_all(bytes: &[u8]) {
    let _ = pcd::from_bytes(bytes);
    let _ = pcd::parse_header(bytes);
    let _ = ply::from_bytes(bytes);
    let _ = lzf::decompress(bytes, bytes.len().saturating_mul(3));
}

#[derive(Debug, Clone)]
enum Mutation {
    Set(usize, u8),
    Truncate(usize),
    Insert(usize, Vec<u8>),
    Remove(usize, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Set(i, b)),
        any::<usize>().prop_map(Mutation::Truncate),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..12))
            .prop_map(|(i, b)| Mutation::Insert(i, b)),
        (any::<usize>(), 1usize..40).prop_map(|(i, n)| Mutation::Remove(i, n)),
        // Header-shaped damage: digits and keywords where numbers were.
        (
            any::<usize>(),
            prop::sample::select(vec![
                b"9999999999".to_vec(),
                b"0".to_vec(),
                b"-1".to_vec(),
                b"nan".to_vec(),
                b"\n".to_vec(),
                b" ".to_vec(),
                b"binary".to_vec(),
                b"list uchar int".to_vec(),
            ])
        )
            .prop_map(|(i, b)| Mutation::Insert(i, b)),
    ]
}

fn apply(bytes: &mut Vec<u8>, m: &Mutation) {
    let len = bytes.len().max(1);
    match m {
        Mutation::Set(i, b) => {
            if let Some(x) = bytes.get_mut(i % len) {
                *x = *b;
            }
        }
        Mutation::Truncate(i) => bytes.truncate(i % len),
        Mutation::Insert(i, b) => {
            let at = (i % len).min(bytes.len());
            bytes.splice(at..at, b.iter().copied());
        }
        Mutation::Remove(i, n) => {
            let at = (i % len).min(bytes.len());
            let end = (at + n).min(bytes.len());
            bytes.drain(at..end);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        read_all(&bytes);
        let _ = image::decode_depth_raw(&bytes);
        let _ = image::decode_colour(&bytes);
    }

    #[test]
    fn random_bytes_after_a_valid_header_never_panic(
        which in 0usize..4,
        tail in prop::collection::vec(any::<u8>(), 0..300),
    ) {
        let heads = [
            "FIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nWIDTH 5\nHEIGHT 2\nDATA binary_compressed\n",
            "FIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nWIDTH 5\nHEIGHT 2\nDATA binary\n",
            "FIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nWIDTH 5\nHEIGHT 2\nDATA ascii\n",
            "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty list uchar int l\nelement face 9\nproperty list int int i\nend_header\n",
        ];
        let mut bytes = heads[which].as_bytes().to_vec();
        bytes.extend(tail);
        read_all(&bytes);
    }

    #[test]
    fn mutated_valid_files_never_panic(
        which in 0usize..9,
        mutations in prop::collection::vec(mutation(), 1..6),
    ) {
        let files = valid_files();
        let mut bytes = files[which % files.len()].clone();
        for m in &mutations {
            apply(&mut bytes, m);
        }
        read_all(&bytes);
    }

    #[test]
    fn mutated_images_never_panic(
        which in 0usize..5,
        mutations in prop::collection::vec(mutation(), 1..4),
    ) {
        let images = valid_images();
        let mut bytes = images[which % images.len()].clone();
        for m in &mutations {
            apply(&mut bytes, m);
        }
        let _ = image::decode_depth_raw(&bytes);
        let _ = image::decode_colour(&bytes);
    }

    #[test]
    fn lzf_round_trips(data in prop::collection::vec(prop::sample::select(vec![0u8, 1, 2, 255]), 0..3000)) {
        let packed = lzf::compress(&data);
        prop_assert_eq!(lzf::decompress(&packed, data.len()).unwrap(), data);
    }
}

/// A raw Kinect v2 recording of one frame (tables of the right sizes, a
/// packet of counting bytes, a short JPEG), as bytes.
fn raw_recording() -> Vec<u8> {
    use pcs_formats::kinect2_raw::*;
    let header = RawHeader {
        camera_id: 1,
        ir_params: [365.0, 365.0, 256.0, 212.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        p0_response: vec![7; P0_TABLES_MIN_BYTES],
        x_table: vec![1.0; PIXELS],
        z_table: vec![2.0; PIXELS],
        lut: vec![3; LUT_ENTRIES],
        serial: "s".into(),
        ..RawHeader::default()
    };
    let mut w = RawRecordingWriter::new(Vec::new(), "fuzz.pcsraw", &header).unwrap();
    let packet: Vec<u8> = (0..DEPTH_PACKET_BYTES).map(|i| i as u8).collect();
    w.append(&RawFrameInfo::default(), &packet, b"\xff\xd8 jpeg")
        .unwrap();
    w.finish().unwrap()
}

/// Every frame of a raw recording until the end or an error.
fn read_raw(bytes: &[u8]) {
    if let Ok(mut r) = pcs_formats::kinect2_raw::RawRecordingReader::new(bytes, "fuzz.pcsraw") {
        while let Ok(Some(_)) = r.next_frame() {}
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn random_bytes_after_the_raw_magic_never_panic(
        tail in prop::collection::vec(any::<u8>(), 0..400),
    ) {
        let mut bytes = pcs_formats::kinect2_raw::FILE_MAGIC.to_vec();
        bytes.extend(tail);
        read_raw(&bytes);
    }

    #[test]
    fn mutated_raw_recordings_never_panic(
        // Where the fields are: the fixed header, the tables' ends, the
        // texts and CRC, the frame header.
        at in prop_oneof![0usize..200, 3_043_500usize..3_043_700],
        mutations in prop::collection::vec(mutation(), 1..4),
    ) {
        let mut bytes = raw_recording();
        for m in &mutations {
            // Mutations land near `at`: the interesting bytes.
            let mut part = bytes.split_off(at.min(bytes.len()));
            let keep = part.split_off(part.len().min(256));
            apply(&mut part, m);
            bytes.extend(part);
            bytes.extend(keep);
        }
        read_raw(&bytes);
    }
}
