//! The payloads as bytes, for transports that cannot share memory (`--transport zenoh`).
//!
//! Shared memory hands the `#[repr(C)]` structs over as they are. A network transport needs
//! bytes, and the structs cannot simply be reinterpreted as bytes: [`ControlMsg`] has padding
//! (after `filter`), whose bytes are undefined, and the workspace denies `unsafe`. So every
//! field is written explicitly, little-endian, in declaration order, after a 16-byte header:
//!
//! | bytes | field |
//! |---|---|
//! | 0..4 | magic `LGW1` |
//! | 4..8 | [`PROTOCOL_VERSION`] (u32) |
//! | 8..12 | payload kind ([`WireKind`], u32) |
//! | 12..16 | length of the body in bytes (u32) |
//!
//! Decoding checks the magic, the version, the kind and that the body has exactly the
//! announced length and exactly the length the kind needs; anything else is a [`WireError`]
//! (the receiver counts it as a rejected message). Decoding reproduces every field the
//! sender wrote, so a decoded payload equals the one shared memory would have delivered.
//!
//! Both variable parts have their length in the body: a [`TickState`] carries `n_robots`
//! entries of [`TICK_PER_ROBOT`] bytes after [`TICK_FIXED`] bytes, a [`ControlMsg`]
//! `n_selected` players of [`CONTROL_PER_PLAYER`] bytes after [`CONTROL_FIXED`] bytes (the
//! selection last). The body must have exactly that length; it is checked before anything
//! is allocated, so a hostile length field is a [`WireError`], never a panic or a large
//! allocation. At N = 256 a tick state is 34.8 KB.

use thiserror::Error;

use crate::{
    ControlMsg, MAX_CONTROL, MAX_HORIZON, MAX_ROBOTS, MAX_STATE, PROTOCOL_VERSION, PhaseTimings,
    PlanEntry, RobotTick, SelectedPlayer, TickState,
};

/// The first four bytes of every encoded payload.
pub const MAGIC: [u8; 4] = *b"LGW1";
/// Length of the header before the body.
pub const HEADER_LEN: usize = 16;

/// Which payload an encoding holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum WireKind {
    /// A [`TickState`].
    TickState = 1,
    /// A [`ControlMsg`].
    Control = 2,
    /// A [`PlanEntry`].
    Plan = 3,
}

/// Why bytes are not a payload of this protocol.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum WireError {
    /// Shorter than the header, or not starting with [`MAGIC`].
    #[error("not a localgames payload (no LGW1 header)")]
    NotAPayload,
    /// Another protocol version.
    #[error("protocol version {0}, expected {PROTOCOL_VERSION}")]
    Version(u32),
    /// Another payload kind than expected.
    #[error("payload kind {got}, expected {expected}")]
    Kind {
        /// The kind in the header.
        got: u32,
        /// The kind the receiver expects.
        expected: u32,
    },
    /// The body does not have the length the header or the kind says.
    #[error("body of {got} bytes, expected {expected}")]
    Length {
        /// Bytes present.
        got: usize,
        /// Bytes needed.
        expected: usize,
    },
    /// A tick state claims more robots (or a control more selected players) than the wire
    /// format can hold.
    #[error("{0} robots, at most {MAX_ROBOTS}")]
    TooManyRobots(u32),
}

/// A payload that has a byte encoding.
pub trait Wire: Sized {
    /// The kind in the header.
    const KIND: WireKind;
    /// Appends the header and the body to `out` (cleared first).
    fn encode(&self, out: &mut Vec<u8>);
    /// Decodes `bytes` (header and body) into `self`, overwriting every field.
    fn decode_into(bytes: &[u8], into: &mut Self) -> Result<(), WireError>;
    /// Where the 16 bytes of the run secret start in the body.
    const SECRET_AT: usize;

    /// [`Wire::encode`] with the secret field zeroed: what goes over a network, where the
    /// payload is authenticated by [`crate::auth`] instead, so that no key ever travels.
    fn encode_public(&self, out: &mut Vec<u8>) {
        self.encode(out);
        let at = HEADER_LEN + Self::SECRET_AT;
        out[at..at + 16].fill(0);
    }
}

fn header(out: &mut Vec<u8>, kind: WireKind) {
    out.clear();
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
    out.extend_from_slice(&(kind as u32).to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
}

/// Writes the body length into the header.
fn finish(out: &mut [u8]) {
    let body = u32::try_from(out.len() - HEADER_LEN).unwrap_or(u32::MAX);
    out[12..16].copy_from_slice(&body.to_le_bytes());
}

/// Checks the header; returns the body.
fn open(bytes: &[u8], kind: WireKind) -> Result<&[u8], WireError> {
    if bytes.len() < HEADER_LEN || bytes[..4] != MAGIC {
        return Err(WireError::NotAPayload);
    }
    let word = |i: usize| u32::from_le_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    if word(4) != PROTOCOL_VERSION {
        return Err(WireError::Version(word(4)));
    }
    if word(8) != kind as u32 {
        return Err(WireError::Kind {
            got: word(8),
            expected: kind as u32,
        });
    }
    let body = &bytes[HEADER_LEN..];
    if body.len() != word(12) as usize {
        return Err(WireError::Length {
            got: body.len(),
            expected: word(12) as usize,
        });
    }
    Ok(body)
}

/// Little-endian field writer.
struct W<'a>(&'a mut Vec<u8>);

impl W<'_> {
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        // Bit pattern, so NaN payloads (the fault injection sends them) survive unchanged.
        self.u64(v.to_bits());
    }
    fn f64s(&mut self, v: &[f64]) {
        v.iter().for_each(|&x| self.f64(x));
    }
}

/// Little-endian field reader over a body whose length was checked beforehand.
struct R<'a>(&'a [u8]);

impl R<'_> {
    fn take<const K: usize>(&mut self) -> [u8; K] {
        let mut a = [0u8; K];
        a.copy_from_slice(&self.0[..K]);
        self.0 = &self.0[K..];
        a
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_bits(self.u64())
    }
    fn f64s(&mut self, v: &mut [f64]) {
        v.iter_mut().for_each(|x| *x = self.f64());
    }
}

fn expect_len(body: &[u8], expected: usize) -> Result<(), WireError> {
    if body.len() == expected {
        Ok(())
    } else {
        Err(WireError::Length {
            got: body.len(),
            expected,
        })
    }
}

/// Fixed part of an encoded [`TickState`] body (before the per-robot entries).
pub const TICK_FIXED: usize = 4 + 4 + 8 + 4 * 4 + 16;
/// Bytes per robot in an encoded [`TickState`] body.
pub const TICK_PER_ROBOT: usize = 4 + 4 + 8 * (MAX_STATE + MAX_CONTROL);

impl Wire for TickState {
    const KIND: WireKind = WireKind::TickState;
    const SECRET_AT: usize = 4 + 4 + 8 + 4 * 4;

    /// Encodes the header and every entry of [`TickState::robots`]; `n_robots` on the wire
    /// is the number of entries (the sender's header field is not trusted to agree).
    fn encode(&self, out: &mut Vec<u8>) {
        header(out, Self::KIND);
        let n = self.robots.len().min(MAX_ROBOTS);
        out.reserve(TICK_FIXED + n * TICK_PER_ROBOT);
        let mut w = W(out);
        w.u32(self.protocol);
        w.u32(self.command);
        w.u64(self.tick);
        w.u32(n as u32);
        w.u32(self.state_dim);
        w.u32(self.control_dim);
        w.u32(self.reserved);
        w.u64(self.secret[0]);
        w.u64(self.secret[1]);
        for r in &self.robots[..n] {
            w.u32(r.reported);
            w.u32(r.inert);
            w.f64s(&r.state);
            w.f64s(&r.last_control);
        }
        finish(out);
    }

    /// Decodes a tick state of any N: the body must be exactly [`TICK_FIXED`] plus
    /// `n_robots` entries (checked before anything is allocated, so the allocation is bounded
    /// by the bytes received), and `n_robots` at most [`MAX_ROBOTS`].
    fn decode_into(bytes: &[u8], ts: &mut Self) -> Result<(), WireError> {
        let body = open(bytes, Self::KIND)?;
        if body.len() < TICK_FIXED {
            return Err(WireError::Length {
                got: body.len(),
                expected: TICK_FIXED,
            });
        }
        let mut r = R(body);
        let (protocol, command, tick, n_robots) = (r.u32(), r.u32(), r.u64(), r.u32());
        if n_robots as usize > MAX_ROBOTS {
            return Err(WireError::TooManyRobots(n_robots));
        }
        let n = n_robots as usize;
        expect_len(body, TICK_FIXED + n * TICK_PER_ROBOT)?;
        ts.head.protocol = protocol;
        ts.head.command = command;
        ts.head.tick = tick;
        ts.head.n_robots = n_robots;
        ts.head.state_dim = r.u32();
        ts.head.control_dim = r.u32();
        ts.head.reserved = r.u32();
        ts.head.secret = [r.u64(), r.u64()];
        ts.robots.clear();
        ts.robots.extend((0..n).map(|_| {
            let mut e = RobotTick {
                reported: r.u32(),
                inert: r.u32(),
                ..RobotTick::default()
            };
            r.f64s(&mut e.state);
            r.f64s(&mut e.last_control);
            e
        }));
        Ok(())
    }
}

/// Length of an encoded [`PlanEntry`] body.
const PLAN_LEN: usize = 4 + 4 + 8 + 4 + 4 + 16 + 8 * MAX_CONTROL * MAX_HORIZON;

impl Wire for PlanEntry {
    const KIND: WireKind = WireKind::Plan;
    const SECRET_AT: usize = 4 + 4 + 8 + 4 + 4;

    fn encode(&self, out: &mut Vec<u8>) {
        header(out, Self::KIND);
        let mut w = W(out);
        w.u32(self.protocol);
        w.u32(self.robot);
        w.u64(self.tick);
        w.u32(self.control_dim);
        w.u32(self.plan_len);
        w.u64(self.secret[0]);
        w.u64(self.secret[1]);
        self.plan.iter().for_each(|u| w.f64s(u));
        finish(out);
    }

    fn decode_into(bytes: &[u8], p: &mut Self) -> Result<(), WireError> {
        let body = open(bytes, Self::KIND)?;
        expect_len(body, PLAN_LEN)?;
        let mut r = R(body);
        p.protocol = r.u32();
        p.robot = r.u32();
        p.tick = r.u64();
        p.control_dim = r.u32();
        p.plan_len = r.u32();
        p.secret = [r.u64(), r.u64()];
        p.plan.iter_mut().for_each(|u| r.f64s(u));
        Ok(())
    }
}

/// Fixed part of an encoded [`ControlMsg`] body (everything but the selection).
pub const CONTROL_FIXED: usize = 4 * 4
    + 8
    + 16
    + 6 * 4
    + 8
    + 8 * MAX_CONTROL
    + 4
    + 8
    + 8
    + 8 * 12
    + 4
    + 4
    + 8 * MAX_CONTROL * MAX_HORIZON;
/// Bytes per selected player in an encoded [`ControlMsg`] body (id and score).
pub const CONTROL_PER_PLAYER: usize = 4 + 8;

impl Wire for ControlMsg {
    const KIND: WireKind = WireKind::Control;
    const SECRET_AT: usize = 4 * 4 + 8;

    /// Encodes the header and every entry of [`ControlMsg::selected`]; `n_selected` on the
    /// wire is the number of entries.
    fn encode(&self, out: &mut Vec<u8>) {
        header(out, Self::KIND);
        let n_selected = self.selected.len().min(MAX_ROBOTS);
        let mut w = W(out);
        w.u32(self.protocol);
        w.u32(self.kind);
        w.u32(self.robot);
        w.u32(self.status);
        w.u64(self.tick);
        w.u64(self.secret[0]);
        w.u64(self.secret[1]);
        w.u32(self.rejected_inputs);
        w.u32(self.reserved);
        w.u32(self.iterations);
        w.u32(n_selected as u32);
        w.u32(self.n_candidates);
        w.u32(self.n_warm_started);
        w.f64(self.residual);
        w.f64s(&self.control);
        w.u32(self.filter);
        w.f64(self.filter_change);
        w.u64(self.latency_ns);
        let t = &self.timings;
        for v in [
            t.wait_tick_ns,
            t.wait_neighbours_ns,
            t.selection_ns,
            t.build_ns,
            t.solve_ns,
            t.publish_ns,
            t.solve_cpu_ns,
            t.compute_cpu_ns,
            t.filter_ns,
            t.received_at_ns,
            t.sent_at_ns,
            t.tick_cpu_ns,
        ] {
            w.u64(v);
        }
        w.u32(self.control_dim);
        w.u32(self.plan_len);
        self.plan.iter().for_each(|u| w.f64s(u));
        for p in &self.selected[..n_selected] {
            w.u32(p.id);
            w.f64(p.score);
        }
        finish(out);
    }

    /// Decodes a control with any number of selected players: `n_selected` (read first) fixes
    /// the body's length exactly, checked before anything is allocated.
    fn decode_into(bytes: &[u8], c: &mut Self) -> Result<(), WireError> {
        let body = open(bytes, Self::KIND)?;
        if body.len() < CONTROL_FIXED {
            return Err(WireError::Length {
                got: body.len(),
                expected: CONTROL_FIXED,
            });
        }
        // n_selected: after protocol, kind, robot, status, tick, secret, rejected_inputs,
        // reserved and iterations.
        let at = 4 * 4 + 8 + 16 + 3 * 4;
        let n_selected =
            u32::from_le_bytes([body[at], body[at + 1], body[at + 2], body[at + 3]]) as usize;
        if n_selected > MAX_ROBOTS {
            return Err(WireError::TooManyRobots(n_selected as u32));
        }
        expect_len(body, CONTROL_FIXED + n_selected * CONTROL_PER_PLAYER)?;
        let mut r = R(body);
        c.protocol = r.u32();
        c.kind = r.u32();
        c.robot = r.u32();
        c.status = r.u32();
        c.tick = r.u64();
        c.secret = [r.u64(), r.u64()];
        c.rejected_inputs = r.u32();
        c.reserved = r.u32();
        c.iterations = r.u32();
        c.n_selected = r.u32();
        c.n_candidates = r.u32();
        c.n_warm_started = r.u32();
        c.residual = r.f64();
        r.f64s(&mut c.control);
        c.filter = r.u32();
        c.filter_change = r.f64();
        c.latency_ns = r.u64();
        c.timings = PhaseTimings {
            wait_tick_ns: r.u64(),
            wait_neighbours_ns: r.u64(),
            selection_ns: r.u64(),
            build_ns: r.u64(),
            solve_ns: r.u64(),
            publish_ns: r.u64(),
            solve_cpu_ns: r.u64(),
            compute_cpu_ns: r.u64(),
            filter_ns: r.u64(),
            received_at_ns: r.u64(),
            sent_at_ns: r.u64(),
            tick_cpu_ns: r.u64(),
        };
        c.control_dim = r.u32();
        c.plan_len = r.u32();
        c.plan.iter_mut().for_each(|u| r.f64s(u));
        c.selected.clear();
        c.selected.extend((0..n_selected).map(|_| SelectedPlayer {
            id: r.u32(),
            reserved: 0,
            score: r.f64(),
        }));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ControlKind, TickCommand};

    fn tick_state(n: usize) -> TickState {
        let mut ts = TickState::with_robots(n);
        ts.tick = 41;
        ts.state_dim = 4;
        ts.control_dim = 2;
        ts.secret = [7, u64::MAX];
        for (i, r) in ts.robots.iter_mut().enumerate() {
            r.reported = (i % 2) as u32;
            r.inert = u32::from(i % 3 == 1);
            r.state[..4].copy_from_slice(&[i as f64, -0.5, 1e-300, f64::MAX]);
            r.last_control[..2].copy_from_slice(&[f64::NAN, -0.0]);
        }
        ts
    }

    /// Compares bit patterns (NaN != NaN as floats) by re-encoding.
    fn same<T: Wire>(a: &T, b: &T) -> bool {
        let (mut x, mut y) = (Vec::new(), Vec::new());
        a.encode(&mut x);
        b.encode(&mut y);
        x == y
    }

    #[test]
    fn tick_states_round_trip_and_carry_only_their_robots() -> Result<(), WireError> {
        let ts = tick_state(3);
        let mut bytes = Vec::new();
        ts.encode(&mut bytes);
        assert_eq!(bytes.len(), HEADER_LEN + TICK_FIXED + 3 * TICK_PER_ROBOT);
        // Stale entries of a larger earlier tick state in the receiver's buffer are gone.
        let mut back = TickState::with_robots(6);
        back.robots[5].state[0] = 9.0;
        back.command = TickCommand::Stop as u32;
        TickState::decode_into(&bytes, &mut back)?;
        assert!(same(&ts, &back));
        assert_eq!((back.robots.len(), back.n_robots), (3, 3));
        assert_eq!(back.command(), Some(TickCommand::Tick));
        assert_eq!(back.tick, 41);
        assert!(back.robots[2].last_control[0].is_nan());
        assert_eq!(back.robots[1].state[3], f64::MAX);
        assert_eq!(back.robots[1].reported, 1);
        assert!(back.robots[1].is_inert() && !back.robots[2].is_inert());
        Ok(())
    }

    #[test]
    fn tick_states_of_more_than_128_robots_round_trip() -> Result<(), WireError> {
        for n in [129, 256, 1000] {
            let ts = tick_state(n);
            let mut bytes = Vec::new();
            ts.encode(&mut bytes);
            assert_eq!(bytes.len(), HEADER_LEN + TICK_FIXED + n * TICK_PER_ROBOT);
            let mut back = TickState::zeroed();
            TickState::decode_into(&bytes, &mut back)?;
            assert!(same(&ts, &back), "N = {n}");
            assert_eq!(back.robots[n - 1].state[0], (n - 1) as f64);
        }
        Ok(())
    }

    fn control(n_selected: usize) -> ControlMsg {
        let mut c = ControlMsg::zeroed();
        c.kind = ControlKind::Ready as u32;
        c.robot = 5;
        c.tick = u64::MAX;
        c.filter_change = 0.25;
        c.control = [1.0, f64::NAN, -2.0, 0.0];
        c.set_selection((0..n_selected).map(|i| (i as u32 * 3, -1.5 * i as f64)));
        c.timings.sent_at_ns = 99;
        c.timings.tick_cpu_ns = 7;
        c.plan_len = 40;
        c.control_dim = 2;
        c.plan[39] = [0.5, -0.5, 0.0, 0.0];
        c
    }

    #[test]
    fn controls_and_plans_round_trip_bit_for_bit() -> Result<(), WireError> {
        let c = control(2);
        let mut bytes = Vec::new();
        c.encode(&mut bytes);
        assert_eq!(
            bytes.len(),
            HEADER_LEN + CONTROL_FIXED + 2 * CONTROL_PER_PLAYER
        );
        let mut back = ControlMsg::zeroed();
        back.set_selection([(9, 9.0); 7]);
        ControlMsg::decode_into(&bytes, &mut back)?;
        assert!(same(&c, &back));
        assert_eq!((back.robot, back.tick, back.n_selected), (5, u64::MAX, 2));
        assert_eq!(back.selected_ids(), [0, 3]);
        assert_eq!(back.selected_scores(), [0.0, -1.5]);
        assert_eq!((back.timings.sent_at_ns, back.timings.tick_cpu_ns), (99, 7));
        assert_eq!(
            (back.plan_len, back.control_dim, back.plan[39][1]),
            (40, 2, -0.5)
        );
        // The full game of a 256-robot run: 255 players.
        let big = control(255);
        big.encode(&mut bytes);
        assert_eq!(
            bytes.len(),
            HEADER_LEN + CONTROL_FIXED + 255 * CONTROL_PER_PLAYER
        );
        ControlMsg::decode_into(&bytes, &mut back)?;
        assert!(same(&big, &back));
        assert_eq!(back.selected[254].id, 254 * 3);

        let mut p = Box::new(PlanEntry::from_control(&c, &crate::RunSecret([3, 4])));
        p.plan[0] = [1.0, 2.0, 3.0, 4.0];
        p.encode(&mut bytes);
        assert_eq!(bytes.len(), HEADER_LEN + PLAN_LEN);
        let mut pp = Box::new(PlanEntry::empty());
        PlanEntry::decode_into(&bytes, &mut pp)?;
        assert!(same(&*p, &*pp));
        assert!(pp.is_plan_of(5, u64::MAX, &crate::RunSecret([3, 4])));
        assert_eq!((pp.plan[0][3], pp.plan[39][1]), (4.0, -0.5));
        Ok(())
    }

    /// Decodes the public encoding of `msg` and checks that exactly the secret changed (to
    /// zero): every other byte equals the full encoding's.
    fn public_differs_only_in_the_secret<T: Wire + Clone>(
        msg: &T,
        set_secret: impl Fn(&mut T),
    ) -> Result<(), WireError> {
        let (mut full, mut public) = (Vec::new(), Vec::new());
        msg.encode(&mut full);
        msg.encode_public(&mut public);
        let at = HEADER_LEN + T::SECRET_AT;
        assert_ne!(full[at..at + 16], [0; 16], "the test message has a secret");
        assert_eq!(public[at..at + 16], [0; 16]);
        assert_eq!(
            (&full[..at], &full[at + 16..]),
            (&public[..at], &public[at + 16..])
        );
        // And the offset is the secret field's: setting the secret to zero gives the public
        // encoding.
        let mut zeroed = msg.clone();
        set_secret(&mut zeroed);
        let mut again = Vec::new();
        zeroed.encode(&mut again);
        assert_eq!(again, public);
        let mut back = zeroed.clone();
        T::decode_into(&public, &mut back)?;
        assert!(same(&zeroed, &back));
        Ok(())
    }

    #[test]
    fn public_encodings_carry_no_secret() -> Result<(), WireError> {
        public_differs_only_in_the_secret(&tick_state(3), |t| t.head.secret = [0; 2])?;
        let mut c = control(2);
        c.secret = [u64::MAX, 3];
        public_differs_only_in_the_secret(&c, |c| c.secret = [0; 2])?;
        let p = PlanEntry::from_control(&c, &crate::RunSecret([3, 4]));
        public_differs_only_in_the_secret(&p, |p| p.secret = [0; 2])
    }

    #[test]
    fn wrong_version_kind_or_length_is_rejected() {
        let mut bytes = Vec::new();
        tick_state(3).encode(&mut bytes);
        let mut into = TickState::zeroed();
        let mut c = ControlMsg::zeroed();

        assert_eq!(
            ControlMsg::decode_into(&bytes, &mut c),
            Err(WireError::Kind {
                got: 1,
                expected: 2
            })
        );
        let mut v = bytes.clone();
        v[4..8].copy_from_slice(&(PROTOCOL_VERSION + 1).to_le_bytes());
        assert_eq!(
            TickState::decode_into(&v, &mut into),
            Err(WireError::Version(PROTOCOL_VERSION + 1))
        );
        assert_eq!(
            TickState::decode_into(&bytes[..bytes.len() - 1], &mut into),
            Err(WireError::Length {
                got: bytes.len() - 1 - HEADER_LEN,
                expected: bytes.len() - HEADER_LEN
            })
        );
        assert_eq!(
            TickState::decode_into(b"LGW", &mut into),
            Err(WireError::NotAPayload)
        );
        // A header that agrees with a body too short for its n_robots.
        let mut short = bytes.clone();
        short.truncate(bytes.len() - TICK_PER_ROBOT);
        finish(&mut short);
        assert!(matches!(
            TickState::decode_into(&short, &mut into),
            Err(WireError::Length { .. })
        ));
        // A body shorter than the fixed part.
        let mut tiny = bytes[..HEADER_LEN + 10].to_vec();
        finish(&mut tiny);
        assert!(matches!(
            TickState::decode_into(&tiny, &mut into),
            Err(WireError::Length {
                expected: TICK_FIXED,
                ..
            })
        ));
        // n_robots that does not match the entries present: more, or beyond the format.
        for (claimed, err) in [
            (4, None),
            (1000, None),
            (u32::MAX, Some(WireError::TooManyRobots(u32::MAX))),
        ] {
            let mut many = bytes.clone();
            many[HEADER_LEN + 16..HEADER_LEN + 20].copy_from_slice(&claimed.to_le_bytes());
            let got = TickState::decode_into(&many, &mut into);
            match err {
                Some(e) => assert_eq!(got, Err(e)),
                None => assert!(matches!(got, Err(WireError::Length { .. })), "{got:?}"),
            }
        }
        let mut ctrl = Vec::new();
        control(3).encode(&mut ctrl);
        let mut longer = ctrl.clone();
        longer.push(0);
        assert!(ControlMsg::decode_into(&longer, &mut c).is_err());
        // n_selected disagreeing with the players present, consistent outer length.
        let at = HEADER_LEN + 52;
        for claimed in [2u32, 4, 1 << 30, u32::MAX] {
            let mut forged = ctrl.clone();
            forged[at..at + 4].copy_from_slice(&claimed.to_le_bytes());
            assert!(
                matches!(
                    ControlMsg::decode_into(&forged, &mut c),
                    Err(WireError::Length { .. } | WireError::TooManyRobots(_))
                ),
                "n_selected = {claimed}"
            );
        }
        let mut cut = ctrl[..HEADER_LEN + 20].to_vec();
        finish(&mut cut);
        assert!(matches!(
            ControlMsg::decode_into(&cut, &mut c),
            Err(WireError::Length {
                expected: CONTROL_FIXED,
                ..
            })
        ));
        // Nothing of a rejected message was kept: the last good decode is intact.
        assert!(ControlMsg::decode_into(&ctrl, &mut c).is_ok());
        assert_eq!(c.selected.len(), 3);
    }
}
