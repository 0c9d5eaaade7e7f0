//! Authentication of the robot link: HMAC-SHA-256 (RFC 2104, FIPS 180-4) of every datagram
//! with a key shared by the driver and the robot (protocol version 2, see [`crate::net`]).
//!
//! The key is read from a file given to both ends (`amber robotd --key` and `amber run
//! --robot-key`). The MAC is computed on the stack from a pre-keyed state (no allocation on the
//! 1 kHz path); tags are compared in constant time.

use std::fmt;
use std::path::Path;

use hmac::{Hmac, KeyInit, Mac};
use sha2::Sha256;

/// Length of the tag appended to an authenticated datagram (the full HMAC-SHA-256 output).
pub const TAG_LEN: usize = 32;
/// Shortest key accepted (bytes): 128 bits.
pub const MIN_KEY_LEN: usize = 16;
/// Longest key file accepted (bytes).
pub const MAX_KEY_LEN: usize = 1024;

/// A shared key, ready to authenticate datagrams.
#[derive(Clone)]
pub struct AuthKey {
    keyed: Hmac<Sha256>,
}

impl fmt::Debug for AuthKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Never print key material.
        f.write_str("AuthKey(..)")
    }
}

impl PartialEq for AuthKey {
    /// Keys are not comparable from outside; two configurations are equal only in whether they
    /// authenticate.
    fn eq(&self, _other: &Self) -> bool {
        true
    }
}

impl AuthKey {
    /// A key from its bytes: [`MIN_KEY_LEN`] ..= [`MAX_KEY_LEN`] of them.
    pub fn new(key: &[u8]) -> Result<Self, String> {
        if key.len() < MIN_KEY_LEN || key.len() > MAX_KEY_LEN {
            return Err(format!(
                "the key has {} bytes; it must have {MIN_KEY_LEN} to {MAX_KEY_LEN} (e.g. `head -c 32 /dev/urandom > key`)",
                key.len()
            ));
        }
        let keyed = Hmac::<Sha256>::new_from_slice(key).map_err(|e| format!("key: {e}"))?;
        Ok(AuthKey { keyed })
    }

    /// The key in a file: its bytes as they are. The file must be a regular file of at most
    /// [`MAX_KEY_LEN`] bytes that neither its group nor others may read (as ssh asks of its keys).
    pub fn from_file(path: &Path) -> Result<Self, String> {
        let what = path.display();
        let meta = std::fs::metadata(path).map_err(|e| format!("key file {what}: {e}"))?;
        if !meta.is_file() {
            return Err(format!("key file {what}: not a regular file"));
        }
        if meta.len() > MAX_KEY_LEN as u64 {
            return Err(format!("key file {what}: {} bytes, more than the limit of {MAX_KEY_LEN}", meta.len()));
        }
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = meta.permissions().mode();
            if mode & 0o077 != 0 {
                return Err(format!(
                    "key file {what}: mode {:o} lets others read it; `chmod 600 {what}`",
                    mode & 0o777
                ));
            }
        }
        let bytes = std::fs::read(path).map_err(|e| format!("key file {what}: {e}"))?;
        AuthKey::new(&bytes).map_err(|e| format!("key file {what}: {e}"))
    }

    /// The tag of `data`.
    pub fn tag(&self, data: &[u8]) -> [u8; TAG_LEN] {
        let mut mac = self.keyed.clone();
        mac.update(data);
        let mut out = [0u8; TAG_LEN];
        out.copy_from_slice(&mac.finalize().into_bytes());
        out
    }

    /// True when `tag` is the tag of `data` (constant-time comparison).
    pub fn verify(&self, data: &[u8], tag: &[u8]) -> bool {
        let mut mac = self.keyed.clone();
        mac.update(data);
        mac.verify_slice(tag).is_ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// RFC 4231, test case 2 (key "Jefe" is shorter than our minimum, so test case 1's 20-byte
    /// key is used).
    #[test]
    fn rfc4231_test_case_1() {
        let key = AuthKey::new(&[0x0b; 20]).unwrap();
        let tag = key.tag(b"Hi There");
        let hex: String = tag.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(hex, "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7");
        assert!(key.verify(b"Hi There", &tag));
        assert!(!key.verify(b"Hi there", &tag));
        assert!(!key.verify(b"Hi There", &tag[..31]));
    }

    #[test]
    fn short_and_long_keys_are_refused() {
        assert!(AuthKey::new(&[1; 15]).unwrap_err().contains("15 bytes"));
        assert!(AuthKey::new(&[1; 1025]).unwrap_err().contains("1025 bytes"));
    }
}
