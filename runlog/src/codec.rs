//! The codec of `log.bin` and `timings.bin`: an 8-byte magic followed by frames. A frame is
//! a 12-byte head, three little-endian `u32`s (the body's length, the CRC-32 of those four
//! length bytes, the CRC-32 of the body), then the body: bincode 2 (serde, standard
//! configuration). bincode stays behind this module: writers and readers see records only.
//!
//! Reading trusts nothing in the file: a length whose own checksum fails, a body whose
//! checksum fails or a body that does not decode is "corrupt at offset N" (the frame's byte
//! offset), never a panic or an allocation beyond [`MAX_FRAME`]; only a file that ends inside
//! a frame whose length is intact counts as truncated (a run killed while writing).

use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;
use thiserror::Error;

use crate::records::{EndRecord, LogHeader, LogRecord, TickRecord, TimingHeader, TimingRecord};
use crate::{FORMAT_VERSION, LOG_FILE, TIMINGS_FILE};

/// Magic bytes of `log.bin` (format 7 on: frames with checksums).
pub const LOG_MAGIC: [u8; 8] = *b"LGAMELG2";
/// Magic bytes of `timings.bin` (format 7 on).
pub const TIMINGS_MAGIC: [u8; 8] = *b"LGAMETM2";
/// The magics of formats 6 and older (frames without checksums), recognized to say so.
const LEGACY_MAGICS: [[u8; 8]; 2] = [*b"LGAMELOG", *b"LGAMETIM"];
/// Largest frame body, and the most a decoded frame may claim (bincode's limit), in bytes:
/// a corrupt length inside a body cannot make the reader allocate more.
pub const MAX_FRAME: u32 = 256 << 20;
/// Bytes of a frame head.
const HEAD: usize = 12;

/// Errors of reading or writing a run log.
#[derive(Debug, Error)]
pub enum LogError {
    /// File-system error.
    #[error("{}: {cause}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        cause: std::io::Error,
    },
    /// Not a log of this format.
    #[error("{}: {reason}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A record could not be encoded.
    #[error("encoding a log record: {0}")]
    Encode(#[from] bincode::error::EncodeError),
}

fn config() -> bincode::config::Configuration {
    bincode::config::standard()
}

/// The frame head of `body`.
fn head(body: &[u8], len: u32) -> [u8; HEAD] {
    let len = len.to_le_bytes();
    let mut h = [0u8; HEAD];
    h[..4].copy_from_slice(&len);
    h[4..8].copy_from_slice(&crc32fast::hash(&len).to_le_bytes());
    h[8..].copy_from_slice(&crc32fast::hash(body).to_le_bytes());
    h
}

struct FrameWriter {
    path: PathBuf,
    w: BufWriter<File>,
}

impl FrameWriter {
    fn create(path: PathBuf, magic: &[u8; 8]) -> Result<Self, LogError> {
        let io = |cause| LogError::Io {
            path: path.clone(),
            cause,
        };
        let file = crate::output::create_regular(&path).map_err(io)?;
        let mut w = BufWriter::new(file);
        w.write_all(magic).map_err(io)?;
        Ok(Self { path, w })
    }

    fn frame<T: Serialize>(&mut self, value: &T) -> Result<(), LogError> {
        let bytes = bincode::serde::encode_to_vec(value, config())?;
        let len = u32::try_from(bytes.len())
            .ok()
            .filter(|&l| l <= MAX_FRAME)
            .ok_or_else(|| LogError::Format {
                path: self.path.clone(),
                reason: "record too large".into(),
            })?;
        let io = |cause| LogError::Io {
            path: self.path.clone(),
            cause,
        };
        self.w.write_all(&head(&bytes, len)).map_err(io)?;
        self.w.write_all(&bytes).map_err(io)?;
        self.w.flush().map_err(io)
    }
}

/// Writes `log.bin` and `timings.bin` of one run, record by record, flushing each.
pub struct LogWriter {
    log: FrameWriter,
    timings: FrameWriter,
}

impl std::fmt::Debug for LogWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogWriter")
            .field("log", &self.log.path)
            .finish_non_exhaustive()
    }
}

impl LogWriter {
    /// Creates (truncates) both files in `dir` and writes the headers.
    pub fn create(dir: &Path, header: &LogHeader, timing: &TimingHeader) -> Result<Self, LogError> {
        let mut log = FrameWriter::create(dir.join(LOG_FILE), &LOG_MAGIC)?;
        log.frame(header)?;
        let mut timings = FrameWriter::create(dir.join(TIMINGS_FILE), &TIMINGS_MAGIC)?;
        timings.frame(timing)?;
        Ok(Self { log, timings })
    }

    /// Appends one tick to both files.
    pub fn tick(&mut self, tick: &TickRecord, timing: &TimingRecord) -> Result<(), LogError> {
        self.log.frame(&LogRecord::Tick(tick.clone()))?;
        self.timings.frame(timing)
    }

    /// Appends the end record.
    pub fn end(&mut self, end: &EndRecord) -> Result<(), LogError> {
        self.log.frame(&LogRecord::End(end.clone()))
    }
}

/// One frame's body and its byte offset in the file.
struct Frame {
    offset: usize,
    body: Vec<u8>,
}

fn corrupt(path: &Path, offset: usize, why: &str) -> LogError {
    LogError::Format {
        path: path.to_path_buf(),
        reason: format!("corrupt at offset {offset}: {why}"),
    }
}

/// Reads the file after checking the magic; returns its frames and whether it ended inside
/// a frame (see the module documentation).
fn read_frames(path: &Path, magic: &[u8; 8]) -> Result<(Vec<Frame>, bool), LogError> {
    let mut bytes = Vec::new();
    File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(|cause| LogError::Io {
            path: path.to_path_buf(),
            cause,
        })?;
    let format = |reason: &str| LogError::Format {
        path: path.to_path_buf(),
        reason: reason.into(),
    };
    if bytes.len() >= 8 && LEGACY_MAGICS.iter().any(|m| bytes[..8] == *m) {
        return Err(format(
            "a log of format 6 or older (frames without checksums): read it with the build that wrote it",
        ));
    }
    if bytes.len() < 8 || &bytes[..8] != magic {
        return Err(format("not a localgames log (bad magic)"));
    }
    let mut frames = Vec::new();
    let mut at = 8;
    while at < bytes.len() {
        let rest = &bytes[at..];
        if rest.len() < HEAD {
            return Ok((frames, true));
        }
        let word = |k: usize| u32::from_le_bytes([rest[k], rest[k + 1], rest[k + 2], rest[k + 3]]);
        if crc32fast::hash(&rest[..4]) != word(4) {
            return Err(corrupt(path, at, "the frame length fails its checksum"));
        }
        let len = word(0);
        if len > MAX_FRAME {
            return Err(corrupt(path, at, &format!("frame length {len} too large")));
        }
        let len = len as usize;
        if rest.len() < HEAD + len {
            return Ok((frames, true));
        }
        let body = &rest[HEAD..HEAD + len];
        if crc32fast::hash(body) != word(8) {
            return Err(corrupt(path, at, "the frame fails its checksum"));
        }
        frames.push(Frame {
            offset: at,
            body: body.to_vec(),
        });
        at += HEAD + len;
    }
    Ok((frames, false))
}

fn decode<T: DeserializeOwned>(path: &Path, frame: &Frame, what: &str) -> Result<T, LogError> {
    let limited = config().with_limit::<{ MAX_FRAME as usize }>();
    bincode::serde::decode_from_slice(&frame.body, limited)
        .map(|(v, _)| v)
        .map_err(|e| corrupt(path, frame.offset, &format!("bad {what}: {e}")))
}

/// Whether `record` holds the header's robots: `N * n` states, `N * m` controls and `N`
/// agent records a tick, `N * n` final states and `N` goal flags at the end; so that every
/// reader can slice a robot's part (as [`RunLog::trajectory`] does) without checking again.
fn check_shape(header: &LogHeader, record: &LogRecord) -> Result<(), String> {
    let (robots, n, m) = (header.n_robots, header.state_dim, header.control_dim);
    let ok = match record {
        LogRecord::Tick(t) => {
            t.states.len() == robots * n
                && t.controls.len() == robots * m
                && t.agents.len() == robots
                && t.inert.len() == robots
        }
        LogRecord::End(e) => {
            e.final_states.len() == robots * n
                && e.reached.len() == robots
                && e.first_reached.len() == robots
        }
    };
    match (ok, record) {
        (true, _) => Ok(()),
        (false, LogRecord::Tick(t)) => Err(format!(
            "tick {} does not hold the header's {robots} robots",
            t.tick
        )),
        (false, LogRecord::End(_)) => Err(format!(
            "the end record does not hold the header's {robots} robots"
        )),
    }
}

/// A run log read back from a run directory.
#[derive(Debug, Clone, PartialEq)]
pub struct RunLog {
    /// Header of `log.bin`.
    pub header: LogHeader,
    /// Tick records in order.
    pub ticks: Vec<TickRecord>,
    /// The end record (absent after a crash).
    pub end: Option<EndRecord>,
    /// Header of `timings.bin` (absent if the file is missing).
    pub timing_header: Option<TimingHeader>,
    /// Timing records in order.
    pub timings: Vec<TimingRecord>,
    /// Whether either file ended inside a frame (the run was killed while writing).
    pub truncated: bool,
}

impl RunLog {
    /// Reads `log.bin` (required) and `timings.bin` (optional) from `dir`.
    pub fn read(dir: &Path) -> Result<Self, LogError> {
        let path = dir.join(LOG_FILE);
        let (frames, mut truncated) = read_frames(&path, &LOG_MAGIC)?;
        let mut frames = frames.into_iter();
        let first = frames.next().ok_or_else(|| LogError::Format {
            path: path.clone(),
            reason: "no header".into(),
        })?;
        let header: LogHeader = decode(&path, &first, "header")?;
        if header.format_version != FORMAT_VERSION {
            return Err(LogError::Format {
                path,
                reason: format!(
                    "format version {} (this build reads {FORMAT_VERSION})",
                    header.format_version
                ),
            });
        }
        let mut ticks = Vec::new();
        let mut end = None;
        for f in frames {
            let record = decode::<LogRecord>(&path, &f, "record")?;
            check_shape(&header, &record).map_err(|why| corrupt(&path, f.offset, &why))?;
            match record {
                LogRecord::Tick(t) => ticks.push(t),
                LogRecord::End(e) => end = Some(e),
            }
        }
        let tpath = dir.join(TIMINGS_FILE);
        let (timing_header, timings) = if tpath.exists() {
            let (frames, t) = read_frames(&tpath, &TIMINGS_MAGIC)?;
            truncated |= t;
            let mut frames = frames.into_iter();
            match frames.next() {
                Some(h) => {
                    let h: TimingHeader = decode(&tpath, &h, "timing header")?;
                    let recs = frames
                        .map(|f| decode(&tpath, &f, "timing record"))
                        .collect::<Result<Vec<TimingRecord>, _>>()?;
                    (Some(h), recs)
                }
                None => (None, Vec::new()),
            }
        } else {
            (None, Vec::new())
        };
        Ok(Self {
            header,
            ticks,
            end,
            timing_header,
            timings,
            truncated,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::records::{AgentRecord, AgentTiming, EndReason};
    use crate::{AgentStatus, FilterRecord};
    use scenario::Scenario;

    fn header() -> Result<LogHeader, Box<dyn std::error::Error>> {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/grid3x3.toml");
        let s = Scenario::load(&path)?.resolve();
        Ok(LogHeader {
            format_version: FORMAT_VERSION,
            protocol_version: messages::PROTOCOL_VERSION,
            n_robots: s.n_robots(),
            state_dim: 4,
            control_dim: 2,
            pos_dim: 2,
            dt: s.dynamics.dt,
            scenario_toml: s.to_toml()?,
        })
    }

    fn tick(k: u64) -> (TickRecord, TimingRecord) {
        let agent = AgentRecord {
            status: AgentStatus::Converged,
            iterations: 3,
            residual: 1e-7,
            selected: vec![1, 2],
            scores: vec![0.5, 0.7],
            candidates: 8,
            warm_started: 2,
            filter: FilterRecord::Modified { change: 0.25 },
            clipped: k.is_multiple_of(2),
            plan: vec![0.5, -0.5, 0.25, 0.0],
        };
        (
            TickRecord {
                tick: k,
                states: vec![k as f64; 36],
                controls: vec![0.5; 18],
                agents: vec![agent; 9],
                inert: (0..9).map(|j| j == 4 && k > 1).collect(),
            },
            TimingRecord {
                tick: k,
                round_trip_ns: 10,
                published_at_ns: 0,
                start_lag_ns: 0,
                agents: vec![Some(AgentTiming::default()); 9],
            },
        )
    }

    #[test]
    fn round_trip_and_truncation() -> Result<(), Box<dyn std::error::Error>> {
        let dir = std::env::temp_dir().join(format!("lg-logtest-{}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        let h = header()?;
        let th = TimingHeader {
            format_version: FORMAT_VERSION,
            n_robots: 9,
            run_id: "x".into(),
        };
        let mut w = LogWriter::create(&dir, &h, &th)?;
        for k in 0..3 {
            let (t, tt) = tick(k);
            w.tick(&t, &tt)?;
        }
        let end = EndRecord {
            ticks: 3,
            final_states: vec![1.0; 36],
            reached: vec![true; 9],
            first_reached: vec![Some(2); 9],
            reason: EndReason::AllReached,
        };
        w.end(&end)?;
        drop(w);
        let log = RunLog::read(&dir)?;
        assert_eq!(log.header, h);
        assert_eq!(log.header.scenario()?, header()?.scenario()?);
        assert_eq!(log.ticks.len(), 3);
        assert_eq!(log.ticks[2], tick(2).0);
        assert_eq!(log.end, Some(end));
        assert_eq!(log.timings.len(), 3);
        assert!(!log.truncated);

        // Cut the log in the middle of the last frame: the complete ticks stay readable.
        let path = dir.join(LOG_FILE);
        let bytes = std::fs::read(&path)?;
        std::fs::write(&path, &bytes[..bytes.len() - 5])?;
        let log = RunLog::read(&dir)?;
        assert!(log.truncated);
        assert_eq!(log.ticks.len(), 3);
        assert_eq!(log.end, None);

        std::fs::write(&path, b"garbage!")?;
        assert!(RunLog::read(&dir).is_err());
        std::fs::write(&path, b"LGAMELOG\x10\0\0\0")?;
        let e = RunLog::read(&dir).err().ok_or("a legacy log was read")?;
        assert!(e.to_string().contains("format 6 or older"), "{e}");
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }

    /// A short log in `dir`: header, two ticks, the end record.
    fn small_log(dir: &Path) -> Result<(), Box<dyn std::error::Error>> {
        std::fs::create_dir_all(dir)?;
        let th = TimingHeader {
            format_version: FORMAT_VERSION,
            n_robots: 9,
            run_id: "x".into(),
        };
        let mut w = LogWriter::create(dir, &header()?, &th)?;
        for k in 0..2 {
            let (t, tt) = tick(k);
            w.tick(&t, &tt)?;
        }
        w.end(&EndRecord {
            ticks: 2,
            final_states: vec![1.0; 36],
            reached: vec![true; 9],
            first_reached: vec![Some(1); 9],
            reason: EndReason::AllReached,
        })?;
        Ok(())
    }

    #[test]
    fn every_single_bit_flip_is_an_error() -> Result<(), Box<dyn std::error::Error>> {
        let dir = std::env::temp_dir().join(format!("lg-logflip-{}", std::process::id()));
        small_log(&dir)?;
        let path = dir.join(LOG_FILE);
        let good = std::fs::read(&path)?;
        RunLog::read(&dir)?;
        // Every bit of the frame heads and the magic, and every 7th bit of the bodies.
        let mut flipped = 0;
        for bit in (0..good.len() * 8).filter(|b| b % 7 == 0 || b / 8 < 8 + HEAD) {
            let mut bytes = good.clone();
            bytes[bit / 8] ^= 1 << (bit % 8);
            std::fs::write(&path, &bytes)?;
            match RunLog::read(&dir) {
                Err(LogError::Format { .. }) => flipped += 1,
                other => panic!("bit {bit}: {other:?}"),
            }
        }
        assert!(flipped > 1000, "{flipped}");
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }

    /// A record of another size than the header says is corrupt (readers slice per robot).
    #[test]
    fn a_record_with_other_robots_than_the_header_is_corrupt()
    -> Result<(), Box<dyn std::error::Error>> {
        let dir = std::env::temp_dir().join(format!("lg-logshape-{}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        let th = TimingHeader {
            format_version: FORMAT_VERSION,
            n_robots: 9,
            run_id: "x".into(),
        };
        let mut w = LogWriter::create(&dir, &header()?, &th)?;
        let (mut t, tt) = tick(0);
        t.agents.pop();
        w.tick(&t, &tt)?;
        drop(w);
        let e = RunLog::read(&dir).err().ok_or("a short tick was read")?;
        assert!(
            e.to_string()
                .contains("tick 0 does not hold the header's 9 robots"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }

    /// A header whose scenario text claims 2^63 - 1 bytes, with valid checksums (a forger's
    /// file, not a bit flip): an error naming the offset, and no allocation of that size.
    #[test]
    fn a_forged_huge_length_inside_a_frame_is_corrupt_not_an_abort()
    -> Result<(), Box<dyn std::error::Error>> {
        let dir = std::env::temp_dir().join(format!("lg-loghuge-{}", std::process::id()));
        small_log(&dir)?;
        let path = dir.join(LOG_FILE);
        let h = header()?;
        let body = bincode::serde::encode_to_vec(&h, config())?;
        // The scenario text follows the two versions; bincode's varint writes 253 and a u64
        // for a length of 2^32 or more.
        let versions = (h.format_version, h.protocol_version);
        let at = bincode::serde::encode_to_vec(versions, config())?.len();
        let mut forged = body[..at].to_vec();
        forged.push(253);
        forged.extend_from_slice(&(u64::MAX >> 1).to_le_bytes());
        forged.extend_from_slice(&body[at..]);
        let mut bytes = LOG_MAGIC.to_vec();
        bytes.extend_from_slice(&head(&forged, u32::try_from(forged.len())?));
        bytes.extend_from_slice(&forged);
        std::fs::write(&path, &bytes)?;
        let e = RunLog::read(&dir)
            .err()
            .ok_or("the forged header was read")?;
        assert!(
            e.to_string().contains("corrupt at offset 8: bad header"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }
}
