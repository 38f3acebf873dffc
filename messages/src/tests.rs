//! Unit tests of the message types.

use crate::*;
use iceoryx2::prelude::SemanticString as _;

#[test]
fn run_ids_are_validated() {
    assert!(RunId::new("abc-123").is_ok());
    assert!(RunId::new("").is_err());
    assert!(RunId::new("ABC").is_err());
    assert!(RunId::new("a/b").is_err());
    assert!(RunId::new(&"a".repeat(33)).is_err());
    let generated = RunId::generate().expect("OS random source");
    assert!(RunId::new(generated.as_str()).is_ok(), "{generated}");
    assert_ne!(RunId::generate().ok(), RunId::generate().ok());
}

#[test]
fn names_contain_run_and_version() -> Result<(), MessagesError> {
    let run = RunId::new("r1")?;
    assert_eq!(
        service_name_string(&run, Topic::Tick),
        "localgames/v7/r1/tick"
    );
    service_name(&run, Topic::Plans)?;
    assert_eq!(plan_key(3, 7), 7);
    assert_eq!(plan_key(3, 8), 6);
    let cfg = iceoryx_config(&run)?;
    assert_eq!(cfg.global.prefix.as_bytes(), b"lg_r1_");
    assert_eq!(
        zenoh_key(&run, Topic::Control, Some(3)),
        "localgames/v7/r1/control/3"
    );
    assert_eq!(zenoh_key(&run, Topic::Tick, None), "localgames/v7/r1/tick");
    assert_eq!(
        zenoh_alive_key(&run, Some(2)),
        "localgames/v7/r1/alive/agent/2"
    );
    assert_eq!(
        zenoh_alive_key(&run, None),
        "localgames/v7/r1/alive/coordinator"
    );
    Ok(())
}

#[test]
fn secrets_are_random_and_round_trip_through_hex() -> Result<(), MessagesError> {
    let a = RunSecret::generate()?;
    let b = RunSecret::generate()?;
    assert_ne!(a, b);
    assert_ne!(a, RunSecret::default());
    assert_eq!(RunSecret::from_hex(&format!("{}\n", a.to_hex()))?, a);
    assert!(a.matches(&a.0) && !a.matches(&b.0) && !a.matches(&[0, 0]));
    assert!(RunSecret::from_hex("abc").is_err());
    assert!(RunSecret::from_hex(&"g".repeat(32)).is_err());
    assert_eq!(format!("{a:?}"), "RunSecret(..)");
    assert_eq!(RunSecret::from_le_bytes(a.to_le_bytes()), a);
    let mut bytes = [0u8; 16];
    bytes[0] = 1;
    bytes[8] = 2;
    assert_eq!(RunSecret::from_le_bytes(bytes), RunSecret([1, 2]));
    Ok(())
}

#[test]
fn codes_round_trip() {
    for s in [
        ControlStatus::Converged,
        ControlStatus::MaxIterations,
        ControlStatus::OutOfTime,
        ControlStatus::LineSearchStalled,
        ControlStatus::Fallback,
        ControlStatus::NoGame,
        ControlStatus::ShiftedPlan,
        ControlStatus::Saddle,
    ] {
        assert_eq!(ControlStatus::from_code(s as u32), Some(s));
    }
    assert_eq!(ControlStatus::from_code(99), None);
    assert_eq!(TickCommand::from_code(1), Some(TickCommand::Stop));
    assert_eq!(ControlKind::from_code(1), Some(ControlKind::Control));
}
