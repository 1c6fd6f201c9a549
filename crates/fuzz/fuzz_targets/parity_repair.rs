//! A version-2 frame sent with parity (the input chooses the group size,
//! the points and which datagrams the link loses or damages), reassembled
//! by a receiver holding the key: a frame delivered is exactly the frame
//! sent, and one loss per group is always repaired.
//!
//! The check is `pcs_fuzz_checks::parity_repair`, which the `mass_fuzz`
//! tests run too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    pcs_fuzz_checks::parity_repair(data);
});
