//! Time to decode one raw depth packet (seed 1 of the synthetic inputs,
//! the fixtures' first), with libfreenect2's default filters and with
//! none, and with the SSE4.1 kernels a CPU without AVX2 runs. libfreenect2's CPU processor on the same packet:
//! `harness/make-fixtures.sh` prints it; `pcs bench --kinect2-decode`
//! measures both in one run.

use criterion::{Criterion, criterion_group, criterion_main};
use pcs_kinect2_decode::synthetic::{synthetic_packet, synthetic_tables};
use pcs_kinect2_decode::{Config, Decoder, DepthIrFrame, DeviceTables, Kernels};

fn decode(c: &mut Criterion) {
    let raw = synthetic_tables(1);
    let tables = DeviceTables::new(&raw.p0_response, &raw.x_table, &raw.z_table, &raw.lut)
        .expect("synthetic tables");
    let packet = synthetic_packet(&raw, 1);
    let mut out = DepthIrFrame::default();
    let no_filters = Config {
        bilateral_filter: false,
        edge_aware_filter: false,
        ..Config::default()
    };
    for (name, config, kernels) in [
        ("default", Config::default(), Kernels::Best),
        ("no filters", no_filters, Kernels::Best),
        ("default, SSE4.1 kernels", Config::default(), Kernels::Sse41),
    ] {
        let mut decoder = Decoder::with_kernels(&tables, config, kernels);
        c.bench_function(&format!("kinect2 depth decode, {name}"), |b| {
            b.iter(|| decoder.decode(&packet, &mut out).expect("a full packet"))
        });
    }
}

criterion_group!(benches, decode);
criterion_main!(benches);
