//! Authentication of the network encoding (`--transport zenoh`): **no key on the wire**.
//!
//! Over shared memory every payload carries the run's [`RunSecret`] (only processes of the
//! run's user can open the segments). A network can be read, so over Zenoh the secret field
//! is zero ([`Wire::encode_public`](crate::wire::Wire::encode_public)) and each payload is
//! authenticated with HMAC-SHA256 (truncated to [`TAG_LEN`] bytes) under **per-robot keys**:
//!
//! - `key_j = HMAC(S, "localgames robot key" | run | j)[..16]` ([`robot_key`]), where `S`
//!   is the run secret, which never leaves the coordinator. Agent `j` gets `key_j` only
//!   (through its stdin or an owner-only file), so a sniffer learns no key and one agent's key
//!   forges nothing of another robot.
//! - **Control** of robot `j` (agent `j` → coordinator): the encoding, then
//!   `HMAC(key_j, "control" | run | encoding)` ([`RobotAuth::seal_control`],
//!   [`RunKeys::open_control`]).
//! - **Tick state** (coordinator → every agent): the encoding, then one plan digest per robot
//!   (below), then one tag per robot, `HMAC(key_j, d)` with
//!   `d = SHA256("tick" | run | encoding | digests)` ([`RunKeys::seal_tick`],
//!   [`RobotAuth::open_tick`]): `N` short MACs instead of a signature, one hash of the body.
//! - **Plan** of robot `r` (coordinator → every agent): not tagged itself; the next tick
//!   state carries `SHA256("plan" | run | encoding)[..16]` of every plan the coordinator put
//!   since the tick before ([`plan_digest`]), and an agent uses a plan only if its digest is
//!   the one of the authenticated tick state (N tags per plan would be `N^2` per tick).
//!
//! Every input is length-prefixed, so no two messages of different kinds or runs hash alike;
//! truncated tags are compared in constant time (`same_tag`: ring's own comparison is not
//! public API, and `ring::hmac::verify` takes whole tags only). A replayed message is
//! authentic, so the receivers also check its tick (agents take only ticks after the last
//! one, the coordinator only controls of the tick it collects).

use core::fmt;

use ring::{digest, hmac};
use thiserror::Error;

use crate::{MessagesError, RunId, RunSecret};

/// Bytes of a tag (HMAC-SHA256 truncated, as in RFC 2104 section 5: 128 bits).
pub const TAG_LEN: usize = 16;
/// Bytes of a plan digest (SHA-256 truncated: 128 bits of second-preimage resistance).
pub const DIGEST_LEN: usize = 16;
/// A plan digest.
pub type PlanDigest = [u8; DIGEST_LEN];
/// The digest of "no plan" in a tick state's table (a real digest is never all zero in
/// practice; an agent never uses a plan whose table entry is this).
pub const NO_PLAN: PlanDigest = [0; DIGEST_LEN];

/// Why bytes are not an authentic message of this run.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum AuthError {
    /// Too short to hold the tags (and digests) the kind needs.
    #[error("too short for its authentication tags")]
    TooShort,
    /// The tag is not this robot's key's: forged, of another run, or altered.
    #[error("authentication tag does not verify")]
    BadTag,
}

fn key(bytes: &[u8]) -> hmac::Key {
    hmac::Key::new(hmac::HMAC_SHA256, bytes)
}

/// Feeds `parts` length-prefixed (u64 little-endian length, then the bytes) to `update`
/// (an HMAC's or a digest's).
fn feed(mut update: impl FnMut(&[u8]), parts: &[&[u8]]) {
    for p in parts {
        update(&(p.len() as u64).to_le_bytes());
        update(p);
    }
}

fn tag_of(key: &hmac::Key, parts: &[&[u8]]) -> [u8; TAG_LEN] {
    let mut ctx = hmac::Context::with_key(key);
    feed(|b| ctx.update(b), parts);
    let full = ctx.sign();
    let mut t = [0u8; TAG_LEN];
    t.copy_from_slice(&full.as_ref()[..TAG_LEN]);
    t
}

/// Constant-time comparison of two tags.
fn same_tag(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Robot `robot`'s key in run `run` of secret `secret` (what agent `robot` is given instead
/// of the secret on a network transport).
pub fn robot_key(secret: &RunSecret, run: &RunId, robot: u32) -> RunSecret {
    RunSecret::from_le_bytes(tag_of(
        &key(&secret.to_le_bytes()),
        &[
            b"localgames robot key",
            run.as_str().as_bytes(),
            &robot.to_le_bytes(),
        ],
    ))
}

/// The digest of a plan's encoding, as a tick state's table carries it.
pub fn plan_digest(run: &RunId, encoding: &[u8]) -> PlanDigest {
    let mut ctx = digest::Context::new(&digest::SHA256);
    feed(
        |b| ctx.update(b),
        &[b"plan", run.as_str().as_bytes(), encoding],
    );
    let mut d = [0u8; DIGEST_LEN];
    d.copy_from_slice(&ctx.finish().as_ref()[..DIGEST_LEN]);
    d
}

fn tick_digest(run: &RunId, encoding: &[u8], digests: &[u8]) -> digest::Digest {
    let mut ctx = digest::Context::new(&digest::SHA256);
    feed(
        |b| ctx.update(b),
        &[b"tick", run.as_str().as_bytes(), encoding, digests],
    );
    ctx.finish()
}

/// The coordinator's keys: every robot's (derived once, at startup).
pub struct RunKeys {
    run: RunId,
    keys: Vec<hmac::Key>,
}

impl fmt::Debug for RunKeys {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("RunKeys")
            .field("run", &self.run)
            .field("robots", &self.keys.len())
            .finish_non_exhaustive()
    }
}

impl RunKeys {
    /// The keys of robots `0..n` of run `run`.
    pub fn new(secret: &RunSecret, run: &RunId, n: usize) -> Self {
        let keys = (0..n as u32)
            .map(|j| key(&robot_key(secret, run, j).to_le_bytes()))
            .collect();
        Self {
            run: run.clone(),
            keys,
        }
    }

    /// Appends the plan digests (one per robot, [`NO_PLAN`] for none) and one tag per robot
    /// to a tick state's encoding.
    pub fn seal_tick(&self, bytes: &mut Vec<u8>, digests: &[PlanDigest]) {
        debug_assert_eq!(digests.len(), self.keys.len());
        let at = bytes.len();
        digests.iter().for_each(|d| bytes.extend_from_slice(d));
        let d = tick_digest(&self.run, &bytes[..at], &bytes[at..]);
        for k in &self.keys {
            let t = tag_of(k, &[d.as_ref()]);
            bytes.extend_from_slice(&t);
        }
    }

    /// The encoding of robot `robot`'s control if its tag verifies under `robot`'s key.
    pub fn open_control<'a>(&self, robot: u32, bytes: &'a [u8]) -> Result<&'a [u8], AuthError> {
        let k = self.keys.get(robot as usize).ok_or(AuthError::BadTag)?;
        let at = bytes
            .len()
            .checked_sub(TAG_LEN)
            .ok_or(AuthError::TooShort)?;
        let (body, tag) = bytes.split_at(at);
        let want = tag_of(k, &[b"control", self.run.as_str().as_bytes(), body]);
        if same_tag(&want, tag) {
            Ok(body)
        } else {
            Err(AuthError::BadTag)
        }
    }

    /// The run these keys belong to.
    pub fn run(&self) -> &RunId {
        &self.run
    }
}

/// One agent's key (robot `j`'s, never the run secret).
pub struct RobotAuth {
    run: RunId,
    robot: u32,
    key: hmac::Key,
}

impl fmt::Debug for RobotAuth {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("RobotAuth")
            .field("run", &self.run)
            .field("robot", &self.robot)
            .finish_non_exhaustive()
    }
}

/// A tick state that verified: its encoding and its table of plan digests.
#[derive(Debug, Clone, Copy)]
pub struct OpenTick<'a> {
    /// The tick state's encoding ([`crate::wire`]).
    pub encoding: &'a [u8],
    /// `N` plan digests of [`DIGEST_LEN`] bytes, robot by robot.
    pub digests: &'a [u8],
}

impl RobotAuth {
    /// Robot `robot`'s authenticator, from its key ([`robot_key`]).
    pub fn new(run: &RunId, robot: u32, robot_key: &RunSecret) -> Self {
        Self {
            run: run.clone(),
            robot,
            key: key(&robot_key.to_le_bytes()),
        }
    }

    /// Appends this robot's tag to its control's encoding.
    pub fn seal_control(&self, bytes: &mut Vec<u8>) {
        let t = tag_of(
            &self.key,
            &[b"control", self.run.as_str().as_bytes(), bytes],
        );
        bytes.extend_from_slice(&t);
    }

    /// Verifies this robot's tag of a tick state of a run of `n` robots.
    pub fn open_tick<'a>(&self, bytes: &'a [u8], n: usize) -> Result<OpenTick<'a>, AuthError> {
        let tail = n
            .checked_mul(DIGEST_LEN + TAG_LEN)
            .ok_or(AuthError::TooShort)?;
        let at = bytes.len().checked_sub(tail).ok_or(AuthError::TooShort)?;
        let (encoding, rest) = bytes.split_at(at);
        let (digests, tags) = rest.split_at(n * DIGEST_LEN);
        let me = self.robot as usize;
        let tag = tags
            .get(me * TAG_LEN..(me + 1) * TAG_LEN)
            .ok_or(AuthError::BadTag)?;
        let d = tick_digest(&self.run, encoding, digests);
        if same_tag(&tag_of(&self.key, &[d.as_ref()]), tag) {
            Ok(OpenTick { encoding, digests })
        } else {
            Err(AuthError::BadTag)
        }
    }

    /// The run this key belongs to.
    pub fn run(&self) -> &RunId {
        &self.run
    }
}

impl OpenTick<'_> {
    /// Robot `r`'s plan digest in the table ([`NO_PLAN`] for a robot outside it).
    pub fn digest(&self, r: u32) -> PlanDigest {
        digest_at(self.digests, r)
    }
}

/// Robot `r`'s plan digest in a tick state's table of digests ([`OpenTick::digests`]);
/// [`NO_PLAN`] for a robot outside it.
pub fn digest_at(digests: &[u8], r: u32) -> PlanDigest {
    let mut d = NO_PLAN;
    if let Some(s) = digests.get(r as usize * DIGEST_LEN..(r as usize + 1) * DIGEST_LEN) {
        d.copy_from_slice(s);
    }
    d
}

/// What an agent is handed by its coordinator (stdin, or an owner-only file): one line with
/// its key (the run secret over shared memory, its robot key over a network) and, over shared
/// memory, the tick publisher's id; then, over TLS, three PEM blocks: the certificate of the
/// run's coordinator CA (the one trusted root), this robot's certificate and its private key.
#[derive(Clone, PartialEq, Eq)]
pub struct Credentials {
    /// The run secret (shared memory) or this robot's key ([`robot_key`], network).
    pub key: RunSecret,
    /// The coordinator's tick publisher id (shared memory).
    pub publisher: Option<u128>,
    /// The TLS identity (network, unless `--insecure`).
    pub tls: Option<TlsIdentity>,
}

/// A TLS identity in PEM: the CA that the peer's certificate must chain to, this side's
/// certificate and its private key.
#[derive(Clone, PartialEq, Eq)]
pub struct TlsIdentity {
    /// The CA certificate trusted for the peer.
    pub ca_pem: String,
    /// This side's certificate.
    pub cert_pem: String,
    /// This side's private key (PKCS#8).
    pub key_pem: String,
}

impl fmt::Debug for Credentials {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Credentials")
            .field("publisher", &self.publisher)
            .field("tls", &self.tls.is_some())
            .finish_non_exhaustive()
    }
}

impl fmt::Debug for TlsIdentity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // The key is never printed.
        f.write_str("TlsIdentity(..)")
    }
}

/// Which end of a TLS link an identity is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TlsRole {
    /// The coordinator's router: listens, requires a client certificate of its CA.
    Listen,
    /// An agent: connects, presents its certificate, trusts only its CA.
    Connect,
}

impl TlsIdentity {
    /// The `transport.link.tls` section of a Zenoh configuration (JSON5) for this identity:
    /// the certificates in memory (`*_base64`), mutual TLS on, and no check of the server's
    /// name (the per-run root names it; see `coordinator::pki`).
    pub fn zenoh_tls_json(&self, role: TlsRole) -> String {
        use base64::Engine as _;
        let b64 = |pem: &str| base64::engine::general_purpose::STANDARD.encode(pem.as_bytes());
        let side = match role {
            TlsRole::Listen => "listen",
            TlsRole::Connect => "connect",
        };
        format!(
            r#"{{ root_ca_certificate_base64: "{}", {side}_certificate_base64: "{}", {side}_private_key_base64: "{}", enable_mtls: true, verify_name_on_connect: false }}"#,
            b64(&self.ca_pem),
            b64(&self.cert_pem),
            b64(&self.key_pem)
        )
    }
}

/// Longest credentials text an agent reads (three PEM blocks of P-256 keys are about 2 KB).
pub const MAX_CREDENTIALS_LEN: usize = 16 * 1024;

impl Credentials {
    /// The text handed to the agent.
    pub fn to_text(&self) -> String {
        let mut s = self.key.to_hex();
        if let Some(p) = self.publisher {
            s.push_str(&format!(" {p:032x}"));
        }
        s.push('\n');
        if let Some(t) = &self.tls {
            for pem in [&t.ca_pem, &t.cert_pem, &t.key_pem] {
                s.push_str(pem.trim_end());
                s.push('\n');
            }
        }
        s
    }

    /// Parses [`Credentials::to_text`].
    pub fn parse(text: &str) -> Result<Self, MessagesError> {
        let bad = MessagesError::InvalidSecret;
        let (first, rest) = text.split_once('\n').unwrap_or((text, ""));
        let mut words = first.split_whitespace();
        let key = RunSecret::from_hex(words.next().unwrap_or_default())?;
        let publisher = words
            .next()
            .map(|w| u128::from_str_radix(w, 16).map_err(|_| bad("publisher id is not hex")))
            .transpose()?;
        if words.next().is_some() {
            return Err(bad("more than two words on the first line"));
        }
        let blocks = pem_blocks(rest)?;
        let tls = match blocks.as_slice() {
            [] => None,
            [
                (ca, "CERTIFICATE"),
                (cert, "CERTIFICATE"),
                (key, "PRIVATE KEY"),
            ] => Some(TlsIdentity {
                ca_pem: (*ca).to_owned(),
                cert_pem: (*cert).to_owned(),
                key_pem: (*key).to_owned(),
            }),
            _ => {
                return Err(bad(
                    "expected a CA certificate, a certificate and a private key",
                ));
            }
        };
        Ok(Self {
            key,
            publisher,
            tls,
        })
    }
}

/// The PEM blocks of `text` (each with its BEGIN and END lines) and their labels; anything
/// outside a block but whitespace is an error.
fn pem_blocks(text: &str) -> Result<Vec<(&str, &str)>, MessagesError> {
    let bad = MessagesError::InvalidSecret;
    let mut out = Vec::new();
    let mut rest = text.trim_start();
    while !rest.is_empty() {
        let label = rest
            .strip_prefix("-----BEGIN ")
            .and_then(|r| r.split_once("-----"))
            .map(|(l, _)| l)
            .ok_or(bad("text outside a PEM block"))?;
        let end = format!("-----END {label}-----");
        let stop = rest
            .find(&end)
            .ok_or(bad("a PEM block without its END line"))?
            + end.len();
        out.push((&rest[..stop], label));
        rest = rest[stop..].trim_start();
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run() -> RunId {
        RunId::new("r-1").unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn robot_keys_differ_per_robot_run_and_secret() {
        let s = RunSecret([1, 2]);
        let other_run = RunId::new("r-2").unwrap_or_else(|e| panic!("{e}"));
        let k0 = robot_key(&s, &run(), 0);
        assert_eq!(k0, robot_key(&s, &run(), 0), "deterministic");
        assert_ne!(k0, robot_key(&s, &run(), 1));
        assert_ne!(k0, robot_key(&s, &other_run, 0));
        assert_ne!(k0, robot_key(&RunSecret([1, 3]), &run(), 0));
        assert_ne!(k0, s, "the key is not the secret");
    }

    #[test]
    fn controls_verify_only_under_their_robots_key_and_unaltered() {
        let s = RunSecret([5, 6]);
        let keys = RunKeys::new(&s, &run(), 3);
        let me = RobotAuth::new(&run(), 1, &robot_key(&s, &run(), 1));
        let mut bytes = b"a control encoding".to_vec();
        me.seal_control(&mut bytes);
        assert_eq!(keys.open_control(1, &bytes), Ok(&b"a control encoding"[..]));
        assert_eq!(
            keys.open_control(2, &bytes),
            Err(AuthError::BadTag),
            "robot 2"
        );
        assert_eq!(
            keys.open_control(9, &bytes),
            Err(AuthError::BadTag),
            "no robot 9"
        );
        for i in 0..bytes.len() {
            let mut flipped = bytes.clone();
            flipped[i] ^= 0x10;
            assert_eq!(
                keys.open_control(1, &flipped),
                Err(AuthError::BadTag),
                "byte {i}"
            );
        }
        assert_eq!(keys.open_control(1, &bytes[..5]), Err(AuthError::TooShort));
        // Another run's keys (same secret, same robot) do not accept it.
        let other = RunKeys::new(&s, &RunId::new("r-2").unwrap_or_else(|e| panic!("{e}")), 3);
        assert_eq!(other.open_control(1, &bytes), Err(AuthError::BadTag));
    }

    #[test]
    fn tick_states_verify_for_every_robot_and_bind_the_plan_digests() {
        let s = RunSecret([7, 8]);
        let n = 4;
        let keys = RunKeys::new(&s, &run(), n);
        let mut digests = vec![NO_PLAN; n];
        digests[2] = plan_digest(&run(), b"plan of robot 2");
        let mut bytes = b"tick encoding".to_vec();
        keys.seal_tick(&mut bytes, &digests);
        assert_eq!(bytes.len(), 13 + n * (DIGEST_LEN + TAG_LEN));
        for j in 0..n as u32 {
            let a = RobotAuth::new(&run(), j, &robot_key(&s, &run(), j));
            let t = a
                .open_tick(&bytes, n)
                .unwrap_or_else(|e| panic!("robot {j}: {e}"));
            assert_eq!(t.encoding, b"tick encoding");
            assert_eq!(t.digest(2), plan_digest(&run(), b"plan of robot 2"));
            assert_eq!((t.digest(0), t.digest(7)), (NO_PLAN, NO_PLAN));
        }
        let a1 = RobotAuth::new(&run(), 1, &robot_key(&s, &run(), 1));
        for i in 0..bytes.len() {
            let mut flipped = bytes.clone();
            flipped[i] ^= 1;
            // Flipping another robot's tag leaves robot 1's valid; anything else breaks it.
            let tags = 13 + n * DIGEST_LEN;
            let own_or_shared = i < tags || (tags + TAG_LEN..tags + 2 * TAG_LEN).contains(&i);
            assert_eq!(
                a1.open_tick(&flipped, n).is_err(),
                own_or_shared,
                "byte {i}"
            );
        }
        // A key derived for robot 1 cannot produce robot 0's tag: robot 0 rejects a tick
        // state "sealed" by agent 1 (who knows only its own key).
        let forged = RunKeys {
            run: run(),
            keys: vec![key(&robot_key(&s, &run(), 1).to_le_bytes()); n],
        };
        let mut fake = b"tick encoding".to_vec();
        forged.seal_tick(&mut fake, &digests);
        let a0 = RobotAuth::new(&run(), 0, &robot_key(&s, &run(), 0));
        assert_eq!(a0.open_tick(&fake, n).err(), Some(AuthError::BadTag));
        assert_eq!(
            a0.open_tick(&bytes[..10], n).err(),
            Some(AuthError::TooShort)
        );
    }

    #[test]
    fn credentials_round_trip_and_reject_junk() -> Result<(), MessagesError> {
        let plain = Credentials {
            key: RunSecret([1, u64::MAX]),
            publisher: Some(0xabc),
            tls: None,
        };
        assert_eq!(Credentials::parse(&plain.to_text())?, plain);
        let pem = |label: &str, body: &str| {
            format!("-----BEGIN {label}-----\n{body}\n-----END {label}-----\n")
        };
        let tls = Credentials {
            key: RunSecret([3, 4]),
            publisher: None,
            tls: Some(TlsIdentity {
                ca_pem: pem("CERTIFICATE", "Q0E="),
                cert_pem: pem("CERTIFICATE", "bWU="),
                key_pem: pem("PRIVATE KEY", "a2V5"),
            }),
        };
        let text = tls.to_text();
        let back = Credentials::parse(&text)?;
        assert_eq!(back.key, tls.key);
        assert_eq!(
            back.tls.as_ref().map(|t| t.key_pem.trim()),
            Some(pem("PRIVATE KEY", "a2V5").trim())
        );
        assert!(
            !format!("{back:?}").contains("a2V5"),
            "keys are never printed"
        );
        for junk in [
            "zz",
            "00000000000000000000000000000001 xyz\n",
            "00000000000000000000000000000001 1 2\n",
            "00000000000000000000000000000001\nhello\n",
            "00000000000000000000000000000001\n-----BEGIN CERTIFICATE-----\nQ0E=\n",
        ] {
            assert!(Credentials::parse(junk).is_err(), "{junk:?}");
        }
        // Two certificates without the key are not an identity.
        let partial = format!(
            "00000000000000000000000000000001\n{}{}",
            pem("CERTIFICATE", "QQ=="),
            pem("CERTIFICATE", "Qg==")
        );
        assert!(Credentials::parse(&partial).is_err());
        Ok(())
    }
}
