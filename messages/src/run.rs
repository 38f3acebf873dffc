//! The identity of a run: its id and its secret.

use core::fmt;

use crate::{MAX_RUN_ID_LEN, MessagesError};

/// The id of one run: lower-case ASCII letters, digits and `-`, at most [`MAX_RUN_ID_LEN`]
/// characters. It makes every service name and shared-memory file of a run unique.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunId(String);

impl RunId {
    /// Validates `id`.
    pub fn new(id: &str) -> Result<Self, MessagesError> {
        let bad = |reason| MessagesError::InvalidRunId {
            id: id.to_owned(),
            reason,
        };
        if id.is_empty() {
            return Err(bad("must not be empty"));
        }
        if id.len() > MAX_RUN_ID_LEN {
            return Err(bad("longer than 32 characters"));
        }
        if !id
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
        {
            return Err(bad("only a-z, 0-9 and '-' are allowed"));
        }
        Ok(Self(id.to_owned()))
    }

    /// A fresh, unguessable id for this process: its pid (so that the files of a dead run
    /// can be attributed to it) and 64 bits from the OS random source (`<pid>-<random>` in
    /// hex, at most 25 characters). Nobody can create a run's files before the run does.
    pub fn generate() -> Result<Self, MessagesError> {
        let mut bytes = [0u8; 8];
        getrandom::fill(&mut bytes).map_err(|e| MessagesError::Random(e.to_string()))?;
        Ok(Self(format!(
            "{:x}-{:016x}",
            std::process::id(),
            u64::from_le_bytes(bytes)
        )))
    }

    /// The id as a string.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for RunId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// The per-run secret: 128 bits from the OS random source, drawn by the coordinator, handed
/// to each agent through its stdin (an inherited pipe: not in argv or the environment, which
/// other processes can read in `/proc`), and carried in every message of the run. A message
/// without it is from outside the run and is discarded (and counted).
#[derive(Clone, Copy, PartialEq, Eq, Default)]
pub struct RunSecret(pub [u64; 2]);

impl fmt::Debug for RunSecret {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Never printed.
        f.write_str("RunSecret(..)")
    }
}

impl RunSecret {
    /// Length of [`RunSecret::to_hex`].
    pub const HEX_LEN: usize = 32;

    /// A fresh secret from the OS random source.
    pub fn generate() -> Result<Self, MessagesError> {
        let mut bytes = [0u8; 16];
        getrandom::fill(&mut bytes).map_err(|e| MessagesError::Random(e.to_string()))?;
        Ok(Self::from_le_bytes(bytes))
    }

    /// The secret of 16 bytes (two little-endian words).
    pub fn from_le_bytes(bytes: [u8; 16]) -> Self {
        let word = |i: usize| {
            let mut w = [0u8; 8];
            w.copy_from_slice(&bytes[i..i + 8]);
            u64::from_le_bytes(w)
        };
        Self([word(0), word(8)])
    }

    /// The 16 bytes of [`RunSecret::from_le_bytes`] (a key's bytes).
    pub fn to_le_bytes(&self) -> [u8; 16] {
        let mut b = [0u8; 16];
        b[..8].copy_from_slice(&self.0[0].to_le_bytes());
        b[8..].copy_from_slice(&self.0[1].to_le_bytes());
        b
    }

    /// 32 lower-case hex digits (what the coordinator writes into an agent's stdin).
    pub fn to_hex(&self) -> String {
        format!("{:016x}{:016x}", self.0[0], self.0[1])
    }

    /// Parses [`RunSecret::to_hex`] (surrounding whitespace ignored).
    pub fn from_hex(s: &str) -> Result<Self, MessagesError> {
        let s = s.trim();
        if s.len() != Self::HEX_LEN || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(MessagesError::InvalidSecret("needs exactly 32 hex digits"));
        }
        let word = |t: &str| {
            u64::from_str_radix(t, 16).map_err(|_| MessagesError::InvalidSecret("not hex"))
        };
        Ok(Self([word(&s[..16])?, word(&s[16..])?]))
    }

    /// Whether `wire` (a message's `secret` field) is this secret (compared without an early
    /// exit).
    pub fn matches(&self, wire: &[u64; 2]) -> bool {
        ((self.0[0] ^ wire[0]) | (self.0[1] ^ wire[1])) == 0
    }
}
