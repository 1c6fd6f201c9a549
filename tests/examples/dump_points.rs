use std::io::Write;
fn main() {
    let mut f = std::fs::File::create("/tmp/w2/points.bin").unwrap();
    for cam in 1..=4u16 {
        for seq in [0u64, 30, 60, 90, 120, 150, 180, 210, 240, 270] {
            let pts = pcs_tests::reference_points(cam, seq, &pcs_geometry::CropBox::default());
            f.write_all(&(cam as u32).to_le_bytes()).unwrap();
            f.write_all(&(pts.len() as u32).to_le_bytes()).unwrap();
            for p in &pts {
                f.write_all(&p.to_le_bytes()).unwrap();
            }
            println!("cam {cam} seq {seq}: {} points", pts.len());
        }
    }
}
