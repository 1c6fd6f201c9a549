use pcs_kinect2_decode::synthetic::{synthetic_packet, synthetic_tables};
use pcs_kinect2_decode::{Config, Decoder, DepthIrFrame, DeviceTables};
fn main() {
    let raw = synthetic_tables(1);
    let tables = DeviceTables::new(&raw.p0_response, &raw.x_table, &raw.z_table, &raw.lut).unwrap();
    let packet = synthetic_packet(&raw, 1);
    let mut out = DepthIrFrame::default();
    let mut d = Decoder::new(&tables, Config::default());
    let mut ms = vec![];
    let n: usize = std::env::args().nth(1).map_or(60, |a| a.parse().unwrap());
    for _ in 0..n {
        let t = std::time::Instant::now();
        d.decode(&packet, &mut out).unwrap();
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    if n > 0 {
        println!("p50 {:.2} min {:.2}", ms[n / 2], ms[0]);
    }
}
