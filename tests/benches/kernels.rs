//! Micro-benchmarks of the per-frame kernels on a realistic frame: the
//! simulated Kinect v2 of camera 1 (512×424) looking at the match scene.
//! Each figure reads best against `frame_copy`, the memory-bandwidth floor
//! (copying one frame's depth and colour buffers).
//!
//! ```sh
//! cargo bench -p pcs-tests --bench kernels
//! ```

use std::hint::black_box;
use std::time::Instant;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use pcs_frame::{DepthFrame, FieldCloud};
use pcs_geometry::{CropBox, DepthRange, Rgb8};
use pcs_wire::{
    AuthKey, FrameEncoder, FrameHeader, MAX_DATAGRAM_LEN, Reassembler, ReassemblerConfig, TAG_LEN,
    V2Options, WirePoint,
};

struct Fixture {
    depth: Box<DepthFrame>,
    deprojector: pcs_transform::Deprojector,
    field: Box<FieldCloud>,
    filtered: Box<FieldCloud>,
    wire_points: Vec<WirePoint>,
    datagrams: Vec<Vec<u8>>,
}

fn fixture(camera: u16) -> Fixture {
    let mut sim = pcs_acquire::simulated_camera(camera).expect("simulated camera");
    let intrinsics = sim.intrinsics();
    let mut depth = DepthFrame::boxed_zeroed();
    depth.header.width = intrinsics.width as u16;
    depth.header.height = intrinsics.height as u16;
    let (d, c) = depth.pixels_mut();
    sim.render(0, d, c);
    let deprojector =
        pcs_transform::Deprojector::new(&intrinsics, &sim.pose(), DepthRange::default());
    let mut field = FieldCloud::boxed_zeroed();
    let (d, c) = depth.pixels();
    deprojector.deproject(d, c, &mut field);
    let mut filtered = FieldCloud::boxed_zeroed();
    pcs_filter::crop(&field, &CropBox::default(), &mut filtered);
    let mut wire_points = Vec::new();
    pcs_publish::pack_points(&filtered, &mut wire_points);
    let mut datagrams = Vec::new();
    FrameEncoder::new()
        .encode(&header(camera, &wire_points), &wire_points, |d| {
            datagrams.push(d.to_vec());
            Ok::<(), ()>(())
        })
        .expect("encodes");
    Fixture {
        depth,
        deprojector,
        field,
        filtered,
        wire_points,
        datagrams,
    }
}

fn header(camera: u16, points: &[WirePoint]) -> FrameHeader {
    FrameHeader {
        camera_id: camera,
        frame_seq: 0,
        capture_time_ns: 1,
        sent_time_ns: 2,
        points_in_frame: points.len() as u32,
    }
}

fn kernels(c: &mut Criterion) {
    let mut f = fixture(1);
    let pixels = f.depth.header.pixels();
    let mut group = c.benchmark_group("frame");
    group.throughput(Throughput::Elements(pixels as u64));

    let mut copy_depth = vec![0u16; pixels];
    let mut copy_colour = vec![Rgb8::default(); pixels];
    group.bench_function("frame_copy", |b| {
        b.iter(|| {
            let (d, c) = f.depth.pixels();
            copy_depth.copy_from_slice(black_box(d));
            copy_colour.copy_from_slice(black_box(c));
        })
    });
    group.bench_function("transform_deproject", |b| {
        b.iter(|| {
            let (d, c) = f.depth.pixels();
            f.deprojector
                .deproject(black_box(d), black_box(c), &mut f.field)
        })
    });
    group.bench_function("filter_crop", |b| {
        b.iter(|| pcs_filter::crop(black_box(&f.field), &CropBox::default(), &mut f.filtered))
    });
    // What the stage runs by default: the crop, then the outlier rule on
    // the points it kept; its cost is the difference from filter_crop.
    let mut filter =
        pcs_filter::Filter::new(CropBox::default(), Some(pcs_filter::OutlierRule::default()));
    let width = usize::from(f.depth.header.width);
    group.bench_function("filter_crop_outliers", |b| {
        b.iter(|| filter.apply(black_box(&f.field), width, &mut f.filtered))
    });
    group.finish();

    let points = f.wire_points.len() as u64;
    let mut group = c.benchmark_group("cloud");
    group.throughput(Throughput::Elements(points));
    let mut packed = Vec::with_capacity(pcs_frame::MAX_PIXELS);
    group.bench_function("publish_pack", |b| {
        b.iter(|| pcs_publish::pack_points(black_box(&f.filtered), &mut packed))
    });
    let mut encoder = FrameEncoder::new();
    let mut sink = [0u8; MAX_DATAGRAM_LEN];
    group.bench_function("publish_encode", |b| {
        let h = header(1, &f.wire_points);
        b.iter(|| {
            encoder
                .encode(&h, black_box(&f.wire_points), |d| {
                    sink[..d.len()].copy_from_slice(d);
                    Ok::<(), ()>(())
                })
                .expect("encodes")
        })
    });
    group.bench_function("client_decode", |b| {
        b.iter(|| {
            let mut n = 0usize;
            for d in &f.datagrams {
                let d = pcs_wire::decode(black_box(d)).expect("valid");
                n += d.points().map(|p| usize::from(p.rgb555 & 1)).sum::<usize>();
            }
            n
        })
    });
    group.bench_function("client_reassemble", |b| {
        let mut reassembler = Reassembler::new(1);
        let mut seq = 0u32;
        let mut datagrams = f.datagrams.clone();
        b.iter(|| {
            // A new frame each time: rewrite the sequence number in place.
            seq = seq.wrapping_add(1);
            for d in &mut datagrams {
                d[24..28].copy_from_slice(&seq.to_le_bytes());
            }
            let now = Instant::now();
            let mut done = None;
            for d in &datagrams {
                if let Some(frame) = reassembler.push(d, now) {
                    done = Some(frame);
                }
            }
            let frame = done.expect("frame completes");
            let len = frame.points.len();
            reassembler.recycle(frame.points);
            len
        })
    });
    group.finish();
    wire_versions(c, &f);

    // Four cameras' frames reassembled and merged into one cloud, as a
    // client does per merged frame.
    let cameras: Vec<Fixture> = (1..=4).map(fixture).collect();
    wire_bytes_per_camera(&cameras);
    let total: usize = cameras.iter().map(|c| c.wire_points.len()).sum();
    let mut group = c.benchmark_group("merge");
    group.throughput(Throughput::Elements(total as u64));
    group.bench_function("reassemble_and_merge_4_cameras", |b| {
        let mut reassemblers: Vec<Reassembler> = (1..=4).map(Reassembler::new).collect();
        let mut seq = 0u32;
        let mut streams: Vec<Vec<Vec<u8>>> = cameras.iter().map(|c| c.datagrams.clone()).collect();
        let mut merged: Vec<WirePoint> = Vec::with_capacity(total);
        b.iter(|| {
            seq = seq.wrapping_add(1);
            merged.clear();
            let now = Instant::now();
            for (r, stream) in reassemblers.iter_mut().zip(&mut streams) {
                for d in stream.iter_mut() {
                    d[24..28].copy_from_slice(&seq.to_le_bytes());
                }
                for d in stream.iter() {
                    if let Some(frame) = r.push(d, now) {
                        merged.extend_from_slice(&frame.points);
                        r.recycle(frame.points);
                    }
                }
            }
            assert_eq!(merged.len(), total);
        })
    });
    // What `pcs vision` does with each merged cloud (the simulator's field
    // and robots; docs/VISION.md).
    let merged: Vec<WirePoint> = cameras
        .iter()
        .flat_map(|c| c.wire_points.iter().copied())
        .collect();
    let mut config = pcs_vision::VisionConfig::default().with_field(&pcs_sim::FIELD);
    config.robot_min_height_mm = 150.0;
    config.ball_diameter_mm = 2.0 * pcs_sim::BALL_RADIUS_MM;
    let mut perception = pcs_vision::Perception::new(config);
    let found = perception.detect(&merged);
    assert_eq!(found.robots.iter().filter(|r| r.team.is_some()).count(), 6);
    group.bench_function("detect_robots_and_ball_4_cameras", |b| {
        b.iter(|| black_box(perception.detect(black_box(&merged))))
    });
    group.finish();
}

/// Wire versions 1 and 2 on camera 1's frame: encoding, reassembling
/// (decoding included), the tag's cost and parity's (a parity datagram per
/// 4 and per 8; `_repair`: the first datagram of every group lost and
/// rebuilt), per frame. The bytes a point of
/// the whole simulated match are `tests/tests/wire_v2.rs`'s.
fn wire_versions(c: &mut Criterion, f: &Fixture) {
    let key = AuthKey::new(b"a 32-byte key for the benchmark!").expect("key");
    let h = header(1, &f.wire_points);
    let encoders = || {
        [
            ("v1", FrameEncoder::new()),
            ("v2", FrameEncoder::v2(V2Options::default())),
            (
                "v2_tagged",
                FrameEncoder::v2(V2Options {
                    field_id: 1,
                    key: Some(key.clone()),
                    parity: 0,
                }),
            ),
            (
                "v2_parity4",
                FrameEncoder::v2(V2Options {
                    parity: 4,
                    ..V2Options::default()
                }),
            ),
            (
                "v2_parity8",
                FrameEncoder::v2(V2Options {
                    parity: 8,
                    ..V2Options::default()
                }),
            ),
        ]
    };
    let mut group = c.benchmark_group("wire");
    group.throughput(Throughput::Elements(f.wire_points.len() as u64));
    let mut sink = [0u8; MAX_DATAGRAM_LEN];
    for (name, mut encoder) in encoders() {
        let mut datagrams = Vec::new();
        encoder
            .encode(&h, &f.wire_points, |d| {
                datagrams.push(d.to_vec());
                Ok::<(), ()>(())
            })
            .expect("encodes");
        let bytes: usize = datagrams.iter().map(Vec::len).sum();
        eprintln!(
            "wire {name}: {} points in {} datagrams, {bytes} bytes, {:.2} bytes a point",
            f.wire_points.len(),
            datagrams.len(),
            bytes as f64 / f.wire_points.len() as f64
        );
        group.bench_function(format!("{name}_encode"), |b| {
            b.iter(|| {
                encoder
                    .encode(&h, black_box(&f.wire_points), |d| {
                        sink[..d.len()].copy_from_slice(d);
                        Ok::<(), ()>(())
                    })
                    .expect("encodes")
            })
        });
        let mut reassembler = Reassembler::with_config(ReassemblerConfig {
            key: (name == "v2_tagged").then(|| key.clone()),
            field_id: if name == "v2_tagged" { 1 } else { 0 },
            ..ReassemblerConfig::new(1)
        });
        // With parity, also the first data datagram of each group lost.
        let lost_first_of_group: Vec<Vec<u8>> = datagrams
            .iter()
            .enumerate()
            .filter(|&(i, _)| i > 0 && !pcs_wire::is_parity(&datagrams[i - 1]))
            .map(|(_, d)| d.clone())
            .collect();
        let runs = [("reassemble", &datagrams), ("repair", &lost_first_of_group)];
        for (what, pushed) in runs {
            if what == "repair" && !name.contains("parity") {
                continue;
            }
            group.bench_function(format!("{name}_{what}"), |b| {
                b.iter(|| {
                    // The same frame again: forget that it was emitted.
                    reassembler.reset();
                    let now = Instant::now();
                    let mut done = None;
                    for d in pushed {
                        if let Some(frame) = reassembler.push(black_box(d), now) {
                            done = Some(frame);
                        }
                    }
                    let frame = done.expect("frame completes");
                    let len = frame.points.len();
                    reassembler.recycle(frame.points);
                    len
                })
            });
        }
        if name == "v2_tagged" {
            // The MAC alone: what tagging adds to each end, per frame.
            group.bench_function("v2_tag_frame", |b| {
                b.iter(|| {
                    datagrams
                        .iter()
                        .map(|d| key.tag(black_box(&d[..d.len() - TAG_LEN]))[0])
                        .fold(0u8, |a, t| a ^ t)
                })
            });
        }
    }
    group.finish();
}

/// Bytes a point and bytes a second (30 fps) of each camera's frame in
/// both wire versions, printed beside the timings.
fn wire_bytes_per_camera(cameras: &[Fixture]) {
    let key = AuthKey::new(b"a 32-byte key for the benchmark!").expect("key");
    eprintln!(
        "wire bytes, frame 0: camera | points | v1 B/pt | v2 B/pt | v2 tagged B/pt | v1 MB/s | v2 MB/s at 30 fps"
    );
    for (camera, f) in (1u16..).zip(cameras) {
        let h = header(camera, &f.wire_points);
        let bytes = |mut encoder: FrameEncoder| {
            let mut n = 0usize;
            encoder
                .encode(&h, &f.wire_points, |d| {
                    n += d.len();
                    Ok::<(), ()>(())
                })
                .expect("encodes");
            n as f64
        };
        let points = f.wire_points.len() as f64;
        let v1 = bytes(FrameEncoder::new());
        let v2 = bytes(FrameEncoder::v2(V2Options::default()));
        let tagged = bytes(FrameEncoder::v2(V2Options {
            field_id: 1,
            key: Some(key.clone()),
            parity: 0,
        }));
        eprintln!(
            "wire bytes, frame 0: {camera} | {points} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2}",
            v1 / points,
            v2 / points,
            tagged / points,
            v1 * 30.0 / 1e6,
            v2 * 30.0 / 1e6
        );
    }
}

criterion_group!(benches, kernels);
criterion_main!(benches);
