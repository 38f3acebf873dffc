//! The Zenoh transport against a foreign Zenoh client (issue 22), with the real binaries over
//! loopback:
//! - with `--insecure` (plain TCP, so the client can join): it sniffs every payload and finds
//!   no key (every secret field zero, no robot key anywhere), and what it forges from them
//!   (controls `u = [50, 50]`, a `Stop`, a tick numbered 10^9, a replayed tick, another
//!   robot's control on robot 0's key) is rejected and counted: the log is byte-identical to
//!   the shared-memory run of the same seed;
//! - by default (mutual TLS with the run's own certificates): a client over plain TCP, over
//!   TLS without a certificate, or with a certificate of another CA cannot open a session,
//!   and 600 held TCP connections do not keep the run's agents out; a process with one
//!   robot's certificate that floods every key changes nothing.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, ensure};
use localgames_tests::remote::{agent_commands, option, start_agent, start_remote_run};
use localgames_tests::{ProcessGuard, exclusive, short_grid3x3, start_run, temp_dir};
use messages::wire::{HEADER_LEN, Wire};
use messages::{ControlMsg, PlanEntry, TickState};
use runlog::{EndReason, RejectKind};
use zenoh::Wait;

const TIMEOUT: Duration = Duration::from_secs(120);

/// A payload and the key it came on.
type Sample = (String, Vec<u8>);
type Sniffed = Arc<Mutex<Vec<Sample>>>;

fn zerr(e: zenoh::Error) -> anyhow::Error {
    anyhow!("{e}")
}

/// A client session of our own to `endpoint` (`extra`: more of the configuration, e.g. a
/// `transport` section).
fn foreign_session(endpoint: &str, extra: &str) -> Result<zenoh::Session> {
    let json = format!(
        r#"{{ mode: "client",
             connect: {{ endpoints: [{endpoint:?}], timeout_ms: 3000, exit_on_failure: true }},
             scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }}
             {extra} }}"#
    );
    let cfg = zenoh::Config::from_json5(&json).map_err(zerr)?;
    zenoh::open(cfg).wait().map_err(zerr)
}

fn start_agents(lines: &[Vec<String>], dir: &Path) -> Result<Vec<ProcessGuard>> {
    lines
        .iter()
        .enumerate()
        .map(|(i, l)| start_agent(l, &dir.join(format!("agent-{i}.log"))))
        .collect()
}

/// The newest sniffed payload on a key ending with `suffix`, and the first.
fn sniffed_on(sniffed: &Sniffed, suffix: &str) -> Option<(Sample, Sample)> {
    let all = sniffed.lock().unwrap_or_else(|e| e.into_inner());
    let first = all.iter().find(|(k, _)| k.ends_with(suffix))?.clone();
    let last = all.iter().rev().find(|(k, _)| k.ends_with(suffix))?.clone();
    Some((first, last))
}

/// Puts what an attacker makes of the sniffed traffic, once per round; returns the number of
/// forged controls put.
fn forge_round(session: &zenoh::Session, sniffed: &Sniffed) -> Result<u64> {
    let Some(((tick_key, first_tick), (_, last_tick))) = sniffed_on(sniffed, "/tick") else {
        return Ok(0);
    };
    let put = |key: &str, bytes: &[u8]| session.put(key, bytes.to_vec()).wait().map_err(zerr);
    // A replay of the first tick state, verbatim (authentic, but old).
    put(&tick_key, &first_tick)?;
    // The newest one turned into a stop command, and into tick 10^9.
    let mut stop = last_tick.clone();
    stop[HEADER_LEN + 4..HEADER_LEN + 8].copy_from_slice(&1u32.to_le_bytes());
    put(&tick_key, &stop)?;
    let mut far = last_tick;
    far[HEADER_LEN + 8..HEADER_LEN + 16].copy_from_slice(&1_000_000_000u64.to_le_bytes());
    put(&tick_key, &far)?;
    let mut forged = 0;
    // Robot 0's newest control with u = [50, 50]; robot 3's put on robot 0's key.
    if let Some((_, (key0, mut c0))) = sniffed_on(sniffed, "/control/0") {
        let at = HEADER_LEN + 72;
        c0[at..at + 8].copy_from_slice(&50f64.to_bits().to_le_bytes());
        c0[at + 8..at + 16].copy_from_slice(&50f64.to_bits().to_le_bytes());
        put(&key0, &c0)?;
        forged += 1;
        if let Some((_, (_, c3))) = sniffed_on(sniffed, "/control/3") {
            put(&key0, &c3)?;
            forged += 1;
        }
    }
    Ok(forged)
}

/// Every sniffed payload of the protocol has a zero secret field, and no robot's key (from
/// the run's credentials files) appears in any payload.
fn check_no_key_on_the_wire(sniffed: &Sniffed, run_dir: &Path, n: u32) -> Result<()> {
    let all = sniffed.lock().unwrap_or_else(|e| e.into_inner());
    ensure!(all.len() > 100, "only {} payloads sniffed", all.len());
    for (key, bytes) in all.iter() {
        let at = if key.ends_with("/tick") {
            TickState::SECRET_AT
        } else if key.contains("/plans/") {
            PlanEntry::SECRET_AT
        } else if key.contains("/control/") {
            ControlMsg::SECRET_AT
        } else {
            continue;
        };
        let field = bytes
            .get(HEADER_LEN + at..HEADER_LEN + at + 16)
            .context("short payload")?;
        ensure!(field == [0; 16], "a secret field on {key} is not zero");
    }
    for r in 0..n {
        let text = std::fs::read_to_string(
            run_dir
                .join("credentials")
                .join(runlog::files::credentials_file(r)),
        )?;
        let creds = messages::auth::Credentials::parse(&text)?;
        let key = creds.key.to_le_bytes();
        let hex = creds.key.to_hex();
        for (k, bytes) in all.iter() {
            ensure!(
                !bytes.windows(16).any(|w| w == key)
                    && !bytes.windows(32).any(|w| w == hex.as_bytes()),
                "robot {r}'s key is in a payload on {k}"
            );
        }
    }
    Ok(())
}

/// Records every sample on `key` that `session` receives into `into`.
fn sniff(
    session: &zenoh::Session,
    key: String,
    into: &Sniffed,
) -> Result<zenoh::pubsub::Subscriber<()>> {
    let sink = into.clone();
    session
        .declare_subscriber(key)
        .callback(move |s| {
            let bytes = s.payload().to_bytes().to_vec();
            sink.lock()
                .unwrap_or_else(|e| e.into_inner())
                .push((s.key_expr().as_str().to_owned(), bytes));
        })
        .wait()
        .map_err(zerr)
}

/// Starts the agents of `lines` (once the router knows the attacker's subscriptions), runs
/// `attack` (one round, returns its count) every `pause` until the run ends, and returns the
/// finished run and the summed counts.
fn attacked_run(
    run: localgames_tests::CoordinatorRun,
    lines: &[Vec<String>],
    dir: &Path,
    pause: Duration,
    mut attack: impl FnMut() -> Result<u64> + Send + 'static,
) -> Result<(localgames_tests::FinishedRun, u64)> {
    std::thread::sleep(Duration::from_millis(300));
    let agents = start_agents(lines, dir)?;
    let done = Arc::new(AtomicBool::new(false));
    let attacker = {
        let done = done.clone();
        std::thread::spawn(move || -> Result<u64> {
            let mut count = 0;
            while !done.load(Ordering::Relaxed) {
                count += attack()?;
                std::thread::sleep(pause);
            }
            Ok(count)
        })
    };
    let finished = run.finish(TIMEOUT);
    done.store(true, Ordering::Relaxed);
    let count = attacker
        .join()
        .map_err(|_| anyhow!("the attacker panicked"))??;
    drop(agents);
    Ok((finished?, count))
}

#[test]
fn a_sniffer_finds_no_key_and_what_it_forges_changes_nothing() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("zenoh-sniffer")?;
    let scenario = short_grid3x3(&dir, None)?;
    let shm = start_run(&scenario, &dir.join("shm"), &["--seed", "2"])?.finish(TIMEOUT)?;
    let run = start_remote_run(&scenario, &dir.join("run"), &["--insecure", "--seed", "2"])?;
    let lines = agent_commands(&run.out)?;
    let endpoint = option(&lines[0], "--connect").context("no --connect")?;
    let spy = foreign_session(endpoint, "")?;
    let sniffed: Sniffed = Arc::default();
    let _sub = sniff(&spy, "localgames/**".to_owned(), &sniffed)?;
    let spied = sniffed.clone();
    let (finished, forged) =
        attacked_run(run, &lines, &dir, Duration::from_millis(40), move || {
            forge_round(&spy, &spied)
        })?;
    let summary = finished.summary()?;
    ensure!(
        summary.end_reason == EndReason::AllReached && summary.goals_reached == 9,
        "{summary:?}"
    );
    ensure!(forged > 0, "nothing was forged");
    let bad = summary
        .rejected_messages
        .get(&RejectKind::BadSecret)
        .copied();
    ensure!(
        bad.is_some_and(|b| b > 0) && bad <= Some(forged),
        "{forged} forged controls, rejected {:?}",
        summary.rejected_messages
    );
    ensure!(
        summary
            .rejected_messages
            .get(&RejectKind::ByAgents)
            .copied()
            > Some(0),
        "the agents rejected nothing: {:?}",
        summary.rejected_messages
    );
    ensure!(
        finished.log_bytes()? == shm.log_bytes()?,
        "the attacked run's log differs from the shared-memory run's"
    );
    check_no_key_on_the_wire(&sniffed, &finished.out, 9)?;
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

/// A certificate and key of a CA of our own, PEM.
fn foreign_identity() -> Result<(String, String)> {
    let ca_key = rcgen::KeyPair::generate()?;
    let mut ca = rcgen::CertificateParams::new(Vec::<String>::new())?;
    ca.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
    let issuer = rcgen::CertifiedIssuer::self_signed(ca, ca_key)?;
    let key = rcgen::KeyPair::generate()?;
    let mut params = rcgen::CertificateParams::new(vec!["localhost".to_owned()])?;
    params
        .distinguished_name
        .push(rcgen::DnType::CommonName, "robot-0");
    params.extended_key_usages = vec![rcgen::ExtendedKeyUsagePurpose::ClientAuth];
    let cert = params.signed_by(&key, &issuer)?;
    Ok((cert.pem(), key.serialize_pem()))
}

#[test]
fn only_holders_of_the_runs_certificates_can_connect() -> Result<()> {
    use base64::Engine as _;
    let _lock = exclusive();
    let dir = temp_dir("zenoh-mtls")?;
    let scenario = short_grid3x3(&dir, None)?;
    let run = start_remote_run(&scenario, &dir.join("run"), &[])?;
    let lines = agent_commands(&run.out)?;
    let endpoint = option(&lines[0], "--connect").context("no --connect")?;
    ensure!(endpoint.starts_with("tls/"), "{endpoint}");
    let b64 = |s: &str| base64::engine::general_purpose::STANDARD.encode(s);
    // The coordinator CA, as robot 0 trusts it.
    let text = std::fs::read_to_string(run.out.join("credentials").join("robot-000.txt"))?;
    let creds = messages::auth::Credentials::parse(&text)?;
    let ca = b64(&creds.tls.context("no TLS identity")?.ca_pem);
    let tls = |more: &str| {
        format!(
            r#", transport: {{ link: {{ tls: {{ root_ca_certificate_base64: "{ca}", verify_name_on_connect: false {more} }} }} }}"#
        )
    };
    let (cert, key) = foreign_identity()?;
    let attempts = [
        (
            "plain TCP",
            endpoint.replacen("tls/", "tcp/", 1),
            String::new(),
        ),
        ("TLS without a certificate", endpoint.to_owned(), tls("")),
        (
            "a certificate of another CA",
            endpoint.to_owned(),
            tls(&format!(
                r#", enable_mtls: true, connect_certificate_base64: "{}", connect_private_key_base64: "{}""#,
                b64(&cert),
                b64(&key)
            )),
        ),
    ];
    for (what, ep, extra) in &attempts {
        ensure!(
            foreign_session(ep, extra).is_err(),
            "{what}: a session opened"
        );
    }
    // 600 held connections that never complete a handshake do not keep the agents out.
    let port = endpoint.rsplit(':').next().context("no port")?;
    let held: Vec<std::net::TcpStream> = (0..600)
        .map(|_| std::net::TcpStream::connect(format!("127.0.0.1:{port}")))
        .collect::<std::io::Result<_>>()?;
    let start = Instant::now();
    let agents = start_agents(&lines, &dir)?;
    let finished = run.finish(TIMEOUT)?;
    eprintln!(
        "run with 600 held connections finished {:.1} s after its agents started",
        start.elapsed().as_secs_f64()
    );
    drop((agents, held));
    let summary = finished.summary()?;
    ensure!(
        summary.end_reason == EndReason::AllReached
            && summary.goals_reached == 9
            && summary.rejected_messages.is_empty(),
        "{summary:?}"
    );
    finished.assert_no_leftovers()?;
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

/// A process holding robot 1's certificate (a compromised agent) may only put robot 1's
/// controls: its flood of tick states, plans, other robots' controls and liveliness puts is
/// dropped by the router's access control before anyone sees it, and it receives no one's
/// controls; the run's log is byte-identical to the shared-memory run's.
#[test]
fn a_robots_certificate_puts_only_that_robots_controls() -> Result<()> {
    use base64::Engine as _;
    let _lock = exclusive();
    let dir = temp_dir("zenoh-acl")?;
    let scenario = short_grid3x3(&dir, None)?;
    let shm = start_run(&scenario, &dir.join("shm"), &["--seed", "2"])?.finish(TIMEOUT)?;
    // The same run without the insider (for the flood's cost, printed).
    let clean = start_remote_run(&scenario, &dir.join("clean"), &["--seed", "2"])?;
    let clean_lines = agent_commands(&clean.out)?;
    let clean = attacked_run(clean, &clean_lines, &dir, Duration::from_millis(1), || {
        Ok(0)
    })?
    .0
    .summary()?;
    let run = start_remote_run(&scenario, &dir.join("run"), &["--seed", "2"])?;
    let lines = agent_commands(&run.out)?;
    let endpoint = option(&lines[0], "--connect").context("no --connect")?;
    let text = std::fs::read_to_string(run.out.join("credentials").join("robot-001.txt"))?;
    let id = messages::auth::Credentials::parse(&text)?
        .tls
        .context("no TLS identity")?;
    let b64 = |s: &str| base64::engine::general_purpose::STANDARD.encode(s);
    let insider = foreign_session(
        endpoint,
        &format!(
            r#", transport: {{ link: {{ tls: {{ root_ca_certificate_base64: "{}", enable_mtls: true, verify_name_on_connect: false, connect_certificate_base64: "{}", connect_private_key_base64: "{}" }} }} }}"#,
            b64(&id.ca_pem),
            b64(&id.cert_pem),
            b64(&id.key_pem)
        ),
    )?;
    // It may subscribe to what every agent gets (the tick states); a subscription to the
    // controls is refused (so is one to `localgames/**`, which covers them).
    let run_id = option(&lines[0], "--run").context("no --run")?;
    let base = format!("localgames/v{}/{run_id}", messages::PROTOCOL_VERSION);
    let sniffed: Sniffed = Arc::default();
    let _subs = [format!("{base}/tick"), format!("{base}/control/*")]
        .map(|key| sniff(&insider, key, &sniffed))
        .into_iter()
        .collect::<Result<Vec<_>>>()?;
    let spied = sniffed.clone();
    // A flood on every key of the run, about one round a millisecond.
    let flood = move || -> Result<u64> {
        let put = |key: &str, bytes: Vec<u8>| insider.put(key, bytes).wait().map_err(zerr);
        let Some(((tick_key, first), _)) = sniffed_on(&spied, "/tick") else {
            return Ok(0);
        };
        let base = tick_key.trim_end_matches("/tick").to_owned();
        put(&tick_key, first.clone())?;
        for r in 0..9 {
            put(&format!("{base}/plans/{r}"), first.clone())?;
            put(&format!("{base}/control/{r}"), b"forged".to_vec())?;
        }
        put(&format!("{base}/alive/coordinator"), b"forged".to_vec())?;
        Ok(20)
    };
    let (finished, puts) = attacked_run(run, &lines, &dir, Duration::from_millis(1), flood)?;
    let summary = finished.summary()?;
    eprintln!(
        "flooded run: {puts} foreign puts, tick round trip median {:.2} ms, wall {:.2} s (without the insider: {:.2} ms, {:.2} s)",
        summary.tick_round_trip.median_ms,
        summary.wall_time_s,
        clean.tick_round_trip.median_ms,
        clean.wall_time_s
    );
    ensure!(puts > 100, "only {puts} puts");
    let rejected = &summary.rejected_messages;
    ensure!(
        summary.end_reason == EndReason::AllReached && summary.goals_reached == 9,
        "{summary:?}"
    );
    let all = sniffed.lock().unwrap_or_else(|e| e.into_inner());
    // Its own puts come back to its own subscriber (Zenoh delivers locally); no agent's.
    ensure!(
        all.iter().any(|(k, _)| k.ends_with("/tick"))
            && all
                .iter()
                .all(|(k, b)| !k.contains("/control/") || b == b"forged"),
        "the insider received {:?}",
        all.iter()
            .map(|(k, _)| k.as_str())
            .collect::<std::collections::BTreeSet<_>>()
    );
    // Its own control key is open to it (bytes that are no control: wrong_protocol), nothing else got through:
    // no agent saw a foreign tick state or plan, the coordinator no robot-0 forgery.
    ensure!(
        rejected.get(&RejectKind::WrongProtocol).copied() > Some(0)
            && rejected.get(&RejectKind::ByAgents).is_none()
            && rejected.get(&RejectKind::BadSecret).is_none(),
        "{rejected:?}"
    );
    ensure!(
        finished.log_bytes()? == shm.log_bytes()?,
        "the log differs from the shared-memory run's"
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
