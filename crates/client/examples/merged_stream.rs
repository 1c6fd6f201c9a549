//! What a team's program starts from: receive the four default cameras,
//! take merged clouds, look at the points. Run beside `pcs up`:
//!
//! ```sh
//! cargo run --release -p pcs-client --example merged_stream
//! ```

use std::time::{Duration, Instant};

use pcs_client::{Client, ClientConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let client = Client::start(ClientConfig::with_default_endpoints(&[1, 2, 3, 4])?)?;
    let until = Instant::now() + Duration::from_secs(10);
    while Instant::now() < until {
        let Some(merged) = client.recv_timeout(Duration::from_millis(500)) else {
            println!("no merged cloud yet (is `pcs up` running?)");
            continue;
        };
        // Points above 100 mm: robots' bodies and heads, not the ball.
        let tall = merged.points().filter(|p| p.z_mm > 100).count();
        let cameras: Vec<u16> = merged.frames.iter().map(|f| f.camera_id).collect();
        println!(
            "merged {} points from cameras {cameras:?}, {tall} above 100 mm",
            merged.point_count()
        );
    }
    for line in client.stats().status_lines() {
        println!("{line}");
    }
    Ok(())
}
