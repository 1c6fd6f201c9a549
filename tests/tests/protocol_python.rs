//! The Python receivers printed in docs/PROTOCOL.md are right: section 14's
//! `decode` (version 1) and section 23's `decode_v2` (version 2), taken from
//! the document as written and run by `python3` (standard library only),
//! agree with the Rust decoder on the Rust encoder's datagrams of a
//! simulated frame, valid and damaged: same points, and for version 2 the
//! same rule named for each rejection. Skips loudly without `python3`.

use std::convert::Infallible;
use std::io::Write;
use std::process::{Command, Stdio};

use pcs_geometry::CropBox;
use pcs_wire::{AuthKey, FrameEncoder, FrameHeader, V2Options, WirePoint, decode_with};

const KEY: &[u8] = b"the installation's key";

/// The document's ```python blocks, in order.
fn python_blocks() -> Vec<String> {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/PROTOCOL.md"))
        .unwrap();
    let mut blocks = Vec::new();
    let mut rest = doc.as_str();
    while let Some(start) = rest.find("```python\n") {
        let body = &rest[start + 10..];
        let end = body.find("\n```").expect("a closed python block");
        blocks.push(body[..end].to_string());
        rest = &body[end..];
    }
    blocks
}

const DRIVER: &str = r#"
import json, sys
for line in sys.stdin:
    case = json.loads(line)
    buf = bytes.fromhex(case["hex"])
    key = bytes.fromhex(case["key"]) if case["key"] is not None else None
    if case["version"] == 1:
        d = decode(buf)
        out = {"error": "invalid"} if d is None else {"points": [list(p) for p in d[1]]}
    else:
        try:
            h, pts = decode_v2(buf, key)
            out = {"points": [list(p) for p in pts], "field_id": h["field_id"]}
        except ValueError as e:
            out = {"error": str(e)}
    print(json.dumps(out))
"#;

struct Case {
    version: u8,
    bytes: Vec<u8>,
    key: Option<Vec<u8>>,
}

fn encode(encoder: &mut FrameEncoder, points: &[WirePoint]) -> Vec<Vec<u8>> {
    let header = FrameHeader {
        camera_id: 2,
        frame_seq: 9,
        capture_time_ns: 1_700_000_000_000_000_000,
        sent_time_ns: 1_700_000_000_001_000_000,
        points_in_frame: points.len() as u32,
    };
    let mut out = Vec::new();
    encoder
        .encode(&header, points, |d| {
            out.push(d.to_vec());
            Ok::<(), Infallible>(())
        })
        .unwrap();
    out
}

/// Valid datagrams of a real frame in both versions, and damaged copies:
/// bit flips, truncations, bytes added, in the header and the points.
fn cases() -> Vec<Case> {
    let points = pcs_tests::reference_points(2, 0, &CropBox::default());
    assert!(points.len() > 1000);
    let key = AuthKey::new(KEY).unwrap();
    let v1 = encode(&mut FrameEncoder::new(), &points);
    let v2 = encode(
        &mut FrameEncoder::v2(V2Options {
            field_id: 3,
            key: None,
            parity: 0,
        }),
        &points,
    );
    let v2_tagged = encode(
        &mut FrameEncoder::v2(V2Options {
            field_id: 3,
            key: Some(key),
            parity: 0,
        }),
        &points,
    );
    let mut cases = Vec::new();
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    for (version, datagrams, keys) in [
        (1u8, &v1, vec![None]),
        (2, &v2, vec![None, Some(KEY.to_vec())]),
        (
            2,
            &v2_tagged,
            vec![
                None,
                Some(KEY.to_vec()),
                Some(b"wrong key, 16+ bytes".to_vec()),
            ],
        ),
    ] {
        for d in datagrams.iter() {
            for key in &keys {
                cases.push(Case {
                    version,
                    bytes: d.clone(),
                    key: key.clone(),
                });
                for _ in 0..6 {
                    let mut bad = d.clone();
                    match next() % 4 {
                        0 => {
                            let bit = (next() as usize) % (bad.len() * 8);
                            bad[bit / 8] ^= 1 << (bit % 8);
                        }
                        1 => {
                            // In the header, where the rules are.
                            let bit = (next() as usize) % (44 * 8);
                            bad[bit / 8] ^= 1 << (bit % 8);
                        }
                        2 => bad.truncate((next() as usize) % bad.len()),
                        _ => bad.push(next() as u8),
                    }
                    // The version byte stays, so each decoder sees its own.
                    if bad.len() > 4 {
                        bad[4] = version;
                    }
                    cases.push(Case {
                        version,
                        bytes: bad,
                        key: key.clone(),
                    });
                }
            }
        }
    }
    // Parity datagrams (section 25): both documented decoders, which know
    // nothing of parity, must drop them (section 14's as not version 1,
    // section 23's as `unsupported_version`), as the Rust data decoder does.
    let with_parity = encode(
        &mut FrameEncoder::v2(V2Options {
            field_id: 3,
            key: Some(AuthKey::new(KEY).unwrap()),
            parity: 4,
        }),
        &points,
    );
    for d in with_parity.iter().filter(|d| pcs_wire::is_parity(d)) {
        for (version, key) in [(1, None), (2, None), (2, Some(KEY.to_vec()))] {
            cases.push(Case {
                version,
                bytes: d.clone(),
                key,
            });
        }
    }
    cases
}

#[test]
fn the_documents_python_decoders_agree_with_the_rust_decoder() {
    if Command::new("python3").arg("--version").output().is_err() {
        eprintln!("SKIPPED: no python3 to run docs/PROTOCOL.md's receivers");
        return;
    }
    let blocks = python_blocks();
    assert_eq!(
        blocks.len(),
        2,
        "section 14's receiver and section 23's decoder"
    );
    let program = format!("{}\n{}\n{DRIVER}", blocks[0], blocks[1]);
    let cases = cases();
    let mut child = Command::new("python3")
        .args(["-c", &program])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut input = String::new();
    for c in &cases {
        let hex: String = c.bytes.iter().map(|b| format!("{b:02x}")).collect();
        let key = match &c.key {
            Some(k) => format!(
                "\"{}\"",
                k.iter().map(|b| format!("{b:02x}")).collect::<String>()
            ),
            None => "null".to_string(),
        };
        input.push_str(&format!(
            "{{\"version\": {}, \"hex\": \"{hex}\", \"key\": {key}}}\n",
            c.version
        ));
    }
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || stdin.write_all(input.as_bytes()));
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap().unwrap();
    assert!(out.status.success(), "python3 failed");
    let lines: Vec<&str> = std::str::from_utf8(&out.stdout).unwrap().lines().collect();
    assert_eq!(lines.len(), cases.len());
    let (mut accepted, mut rejected) = (0, 0);
    for (c, line) in cases.iter().zip(lines) {
        let py: serde_json::Value = serde_json::from_str(line).unwrap();
        let key = c.key.as_ref().map(|k| AuthKey::new(k).unwrap());
        let rust = decode_with(&c.bytes, key.as_ref());
        match (&rust, py.get("error")) {
            (Ok(d), None) => {
                accepted += 1;
                // Section 14 gives the colour as 8-bit channels, section
                // 23 as RGB555.
                let points: Vec<Vec<i64>> = d
                    .points()
                    .map(|p| {
                        let xyz = [p.x_mm, p.y_mm, p.z_mm].map(i64::from);
                        if c.version == 1 {
                            xyz.into_iter().chain(p.rgb().map(i64::from)).collect()
                        } else {
                            xyz.into_iter().chain([i64::from(p.rgb555)]).collect()
                        }
                    })
                    .collect();
                assert!(
                    py["points"] == serde_json::json!(points),
                    "version {}: the points differ, first Python point {}, Rust {:?}",
                    c.version,
                    py["points"][0],
                    points.first()
                );
            }
            (Err(e), Some(name)) => {
                rejected += 1;
                if c.version == 2 {
                    assert_eq!(name, e.kind().name(), "{:02x?}", c.bytes);
                }
            }
            _ => panic!(
                "version {}: Rust says {rust:?}, the document's Python {line}: {:02x?}",
                c.version, c.bytes
            ),
        }
    }
    eprintln!("{accepted} datagrams accepted and {rejected} rejected alike");
    assert!(accepted > 100 && rejected > 100);
}
