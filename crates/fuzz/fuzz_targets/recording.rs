//! Bytes as a pcs recording: header, then every frame until the first
//! error. Never a panic; frames read have the header's size.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pcs_formats::recording::RecordingReader;

fuzz_target!(|data: &[u8]| {
    let Ok(mut reader) = RecordingReader::new(data, "fuzz.pcsrec") else {
        return;
    };
    let pixels = reader.header().pixels();
    while let Ok(Some(frame)) = reader.next_frame() {
        assert_eq!(frame.depth_mm.len(), pixels);
        assert_eq!(frame.colour.len(), pixels);
    }
});
