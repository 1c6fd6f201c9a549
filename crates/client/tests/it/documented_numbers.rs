//! The numbers `docs/PROTOCOL.md` gives for the Rust client are the code's:
//! each is written in bold right after a fixed phrase ("a queue of **4**"),
//! found here and compared with the constant.

use pcs_client::{
    DEFAULT_MERGED_QUEUE_LEN, FRAMES_QUEUED_PER_CAMERA, MERGER_SEND_TIMEOUT, READ_TIMEOUT,
};

/// The bold number right after `phrase` in `text` (whitespace and line
/// breaks count as one space); the phrase must occur once with a number.
fn documented_number(doc: &str, text: &str, phrase: &str) -> u64 {
    let text = text.split_whitespace().collect::<Vec<_>>().join(" ");
    let marked = format!("{phrase} **");
    let found: Vec<usize> = text.match_indices(&marked).map(|(i, _)| i).collect();
    assert_eq!(
        found.len(),
        1,
        "{doc}: \"{marked}N**\" must occur exactly once, found {} times",
        found.len()
    );
    let rest = &text[found[0] + marked.len()..];
    let number = &rest[..rest.find("**").unwrap_or(rest.len())];
    number
        .parse()
        .unwrap_or_else(|e| panic!("{doc}: \"{phrase} **{number}**\" is not a number: {e}"))
}

#[test]
fn protocol_md_states_the_clients_numbers() {
    let doc = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/PROTOCOL.md");
    let text = std::fs::read_to_string(doc).unwrap();
    let number = |phrase| documented_number("docs/PROTOCOL.md", &text, phrase);
    assert_eq!(
        number("checks at least every"),
        READ_TIMEOUT.as_millis() as u64,
        "idle expiry check, ms"
    );
    assert_eq!(
        number("one queue of"),
        FRAMES_QUEUED_PER_CAMERA as u64,
        "frames queued per camera"
    );
    assert_eq!(
        number("waits up to"),
        MERGER_SEND_TIMEOUT.as_millis() as u64,
        "wait for the merger before dropping a frame, ms"
    );
    assert_eq!(
        number("wait for the user in a queue of"),
        DEFAULT_MERGED_QUEUE_LEN as u64,
        "merged-cloud queue"
    );
}
