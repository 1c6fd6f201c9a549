//! Version 2's authentication tag: HMAC-SHA-256 of the datagram under a key
//! shared by the sender and its receivers, truncated to 16 bytes.
//!
//! HMAC-SHA-256 because every language a team may write a receiver in has
//! it in its standard library (Python: `hmac`, `hashlib`); 16 bytes (128
//! bits) because a forger gets one try per datagram, online.

use std::path::Path;

use hmac::{Hmac, KeyInit, Mac};
use sha2::Sha256;
use thiserror::Error;

/// Bytes of the tag at the end of an authenticated version-2 datagram.
pub const TAG_LEN: usize = 16;
/// Shortest key accepted, in bytes: 128 bits.
pub const MIN_KEY_LEN: usize = 16;
/// Longest key file read, in bytes: a key is short; a long file is a
/// mistake (a wrong path), not a key.
pub const MAX_KEY_LEN: usize = 4096;

/// A key that is not acceptable.
#[derive(Debug, Error)]
pub enum KeyError {
    #[error("key file {path}: cannot read it: {source}")]
    Unreadable {
        path: String,
        source: std::io::Error,
    },
    #[error("key file {path}: {len} bytes; a key needs at least {MIN_KEY_LEN}")]
    TooShort { path: String, len: usize },
    #[error("key file {path}: more than {MAX_KEY_LEN} bytes; that is not a key file")]
    TooLong { path: String },
}

/// The shared key of an installation. Holds HMAC's keyed state, so each
/// datagram costs only the hashing of its bytes.
#[derive(Clone)]
pub struct AuthKey {
    mac: Hmac<Sha256>,
    /// SHA-256 of the key, to compare keys without keeping them in the clear.
    id: [u8; 32],
}

impl AuthKey {
    /// A key from its bytes (at least [`MIN_KEY_LEN`], at most [`MAX_KEY_LEN`]).
    pub fn new(key: &[u8]) -> Result<AuthKey, KeyError> {
        Self::named(key, "(in memory)")
    }

    /// The key is the file's bytes exactly (a trailing newline included),
    /// so every implementation reads the same key from the same file.
    pub fn from_file(path: &Path) -> Result<AuthKey, KeyError> {
        let name = path.display().to_string();
        let meta = std::fs::metadata(path).map_err(|source| KeyError::Unreadable {
            path: name.clone(),
            source,
        })?;
        if meta.len() > MAX_KEY_LEN as u64 {
            return Err(KeyError::TooLong { path: name });
        }
        let bytes = std::fs::read(path).map_err(|source| KeyError::Unreadable {
            path: name.clone(),
            source,
        })?;
        Self::named(&bytes, &name)
    }

    fn named(key: &[u8], path: &str) -> Result<AuthKey, KeyError> {
        if key.len() < MIN_KEY_LEN {
            return Err(KeyError::TooShort {
                path: path.to_string(),
                len: key.len(),
            });
        }
        if key.len() > MAX_KEY_LEN {
            return Err(KeyError::TooLong {
                path: path.to_string(),
            });
        }
        // HMAC takes keys of any length, so this cannot fail; the error
        // path keeps the crate free of unwrap.
        let mac =
            <Hmac<Sha256> as KeyInit>::new_from_slice(key).map_err(|_| KeyError::TooLong {
                path: path.to_string(),
            })?;
        let id = {
            use sha2::Digest;
            Sha256::digest(key).into()
        };
        Ok(AuthKey { mac, id })
    }

    /// The tag of `data`: the first 16 bytes of HMAC-SHA-256(key, data).
    pub fn tag(&self, data: &[u8]) -> [u8; TAG_LEN] {
        let mut mac = self.mac.clone();
        mac.update(data);
        let full = mac.finalize().into_bytes();
        let mut tag = [0u8; TAG_LEN];
        for (t, f) in tag.iter_mut().zip(full.iter()) {
            *t = *f;
        }
        tag
    }

    /// `tag` is `data`'s tag (compared in constant time).
    pub fn verify(&self, data: &[u8], tag: &[u8]) -> bool {
        let mut mac = self.mac.clone();
        mac.update(data);
        tag.len() == TAG_LEN && mac.verify_truncated_left(tag).is_ok()
    }
}

impl PartialEq for AuthKey {
    fn eq(&self, other: &AuthKey) -> bool {
        self.id == other.id
    }
}

impl Eq for AuthKey {}

impl std::fmt::Debug for AuthKey {
    /// Never the key itself.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("AuthKey(..)")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The value is Python's:
    /// `hmac.new(b"JefeJefeJefeJefe", b"what do ya want for nothing?", "sha256").hexdigest()[:32]`.
    #[test]
    fn tag_is_truncated_hmac_sha256() {
        let key = AuthKey::new(b"JefeJefeJefeJefe").unwrap();
        let tag = key.tag(b"what do ya want for nothing?");
        let hex: String = tag.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(hex, "2ccd85dfc8d18cb5d84fef4b19855469");
        assert!(key.verify(b"what do ya want for nothing?", &tag));
        let mut bad = tag;
        bad[15] ^= 1;
        assert!(!key.verify(b"what do ya want for nothing?", &bad));
        assert!(!key.verify(b"what do ya want for nothing!", &tag));
        assert!(!key.verify(b"what do ya want for nothing?", &tag[..15]));
    }

    #[test]
    fn short_long_and_missing_keys_are_refused_naming_the_file() {
        assert!(matches!(
            AuthKey::new(b"short"),
            Err(KeyError::TooShort { len: 5, .. })
        ));
        let e = AuthKey::from_file(Path::new("/nonexistent/pcs.key")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/pcs.key"), "{e}");
        assert!(e.to_string().contains("cannot read"), "{e}");
        assert_eq!(
            format!("{:?}", AuthKey::new(&[7; 16]).unwrap()),
            "AuthKey(..)"
        );
        assert_eq!(
            AuthKey::new(&[7; 16]).unwrap(),
            AuthKey::new(&[7; 16]).unwrap()
        );
        assert_ne!(
            AuthKey::new(&[7; 16]).unwrap(),
            AuthKey::new(&[8; 16]).unwrap()
        );
    }
}
