//! One shared-memory hop, both ends in one process: loan a `DepthFrame`,
//! write it in place, send, wake the receiver, receive it without a copy.
//!
//! ```sh
//! cargo run -p pcs-frame --example one_hop
//! ```

use std::time::Duration;

use pcs_frame::DepthFrame;
use pcs_frame::channel::Shm;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let shm = Shm::open("example", "one-hop")?;
    let mut receiver = shm.receiver::<DepthFrame>("example/depth")?;
    let mut sender = shm.sender::<DepthFrame>("example/depth")?;

    // Two rounds of three frames; the receiver buffers two, so in each round
    // the oldest waiting frame is replaced. Drops are counted from gaps
    // between frames the receiver has seen, so the first round counts none.
    for round in 0..2u64 {
        for seq in round * 3..round * 3 + 3 {
            let mut loan = sender.loan()?;
            let frame = loan.frame_mut(); // 1.5 MB in shared memory, not on the stack
            frame.header.seq = seq;
            frame.header.width = 512;
            frame.header.height = 424;
            let (depth, _colour) = frame.pixels_mut();
            depth.fill(1000 + seq as u16);
            loan.send()?;
        }

        receiver.wait(Duration::from_millis(100))?;
        while let Some(sample) = receiver.receive()? {
            let frame = sample.payload();
            println!(
                "frame {}: {} px, depth[0] = {} mm",
                frame.header.seq,
                frame.header.pixels(),
                frame.depth_mm[0]
            );
        }
        println!("dropped on the hop so far: {}", receiver.dropped());
    }
    Ok(())
}
