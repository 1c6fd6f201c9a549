//! The numbers `docs/PROTOCOL.md` and `docs/VIEWER.md` give are the
//! code's: each is written in bold right after a fixed phrase ("remembers
//! the last **8** abandoned sequence numbers"), found here and compared
//! with the constant it documents. One place for every crate's documented
//! numbers, so they share one reading of the marking.

use pcs_client::{
    DEFAULT_MERGED_QUEUE_LEN, FRAMES_QUEUED_PER_CAMERA, MERGER_SEND_TIMEOUT, READ_TIMEOUT,
};
use pcs_viewer::ViewerConfig;
use pcs_wire::{
    ABANDONED_MEMORY, DEFAULT_INCOMPLETE_TIMEOUT, DEFAULT_MAX_FRAMES_IN_PROGRESS,
    MAX_POINTS_PER_DATAGRAM_V2, MIN_KEY_LEN, TAG_LEN,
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
fn protocol_md_states_the_receivers_numbers() {
    let doc = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/PROTOCOL.md");
    let text = std::fs::read_to_string(doc).unwrap();
    let number = |phrase| documented_number("docs/PROTOCOL.md", &text, phrase);
    assert_eq!(
        number("remembers the last"),
        ABANDONED_MEMORY as u64,
        "abandoned sequence numbers remembered"
    );
    assert_eq!(
        number("incomplete timeout (default"),
        DEFAULT_INCOMPLETE_TIMEOUT.as_millis() as u64,
        "incomplete timeout, ms"
    );
    assert_eq!(
        number("(the Rust receiver:"),
        DEFAULT_MAX_FRAMES_IN_PROGRESS as u64,
        "frames in progress"
    );
}

#[test]
fn protocol_md_states_version_2s_numbers() {
    let doc = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/PROTOCOL.md");
    let text = std::fs::read_to_string(doc).unwrap();
    let number = |phrase| documented_number("docs/PROTOCOL.md", &text, phrase);
    assert_eq!(
        number("a datagram carries at most"),
        MAX_POINTS_PER_DATAGRAM_V2 as u64,
        "points in a version-2 datagram"
    );
    assert_eq!(
        number("if `flags` bit 0 is set, a"),
        TAG_LEN as u64,
        "tag length"
    );
    assert_eq!(
        number("a trailing newline included, at least"),
        MIN_KEY_LEN as u64,
        "shortest key"
    );
}

#[test]
fn protocol_md_states_the_clients_numbers() {
    let doc = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/PROTOCOL.md");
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

#[test]
fn viewer_md_states_the_viewers_numbers() {
    let doc = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/VIEWER.md");
    let text = std::fs::read_to_string(doc).unwrap();
    let number = |phrase| documented_number("docs/VIEWER.md", &text, phrase);
    let defaults = ViewerConfig::default();
    assert_eq!(
        number("`--display-hz` (default") as f64,
        defaults.display_hz
    );
    assert_eq!(
        number("`--max-points` (default") as usize,
        defaults.max_points_per_message
    );
    assert_eq!(number("At most") as usize, defaults.max_connections);
    assert_eq!(
        number("(`max_connections`) and") as usize,
        defaults.max_connections_per_peer
    );
    assert_eq!(
        number("must arrive within"),
        pcs_viewer::HEAD_DEADLINE.as_secs()
    );
    assert_eq!(
        number("A WebSocket silent for"),
        defaults.websocket_idle_timeout.as_secs() / 3,
        "pinged after a third of the idle timeout"
    );
    assert_eq!(
        number("one silent for"),
        defaults.websocket_idle_timeout.as_secs()
    );
}

#[test]
fn viewer_md_states_the_foxglove_endpoints_numbers() {
    let doc = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/VIEWER.md");
    let text = std::fs::read_to_string(doc).unwrap();
    let number = |phrase| documented_number("docs/VIEWER.md", &text, phrase);
    let defaults = pcs_viewer::foxglove::FoxgloveConfig::default();
    assert_eq!(
        number("takes longer than"),
        defaults.write_timeout.as_secs()
    );
    assert_eq!(number("that channel, and at most") as f64, defaults.max_hz);
    assert_eq!(
        number("viewer's (below):") as usize,
        defaults.max_connections
    );
    assert_eq!(
        number("connections,") as usize,
        defaults.max_connections_per_peer
    );
    assert_eq!(number("per peer,"), defaults.idle_timeout.as_secs());
    assert!(text.contains(&format!(
        "`ws://127.0.0.1:{}`",
        pcs_viewer::foxglove::DEFAULT_PORT
    )));
}
