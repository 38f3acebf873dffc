//! A read-only view of a run as it goes: [`TickObserver`] sees the log header, every tick
//! record and the end record, each right after it was written to `log.bin`.
//!
//! It exists for live viewers (`coordinator run --live` in the `lab` crate); the tick loop
//! stays theirs to slow down, so an observer must return quickly (hand the record to another
//! thread, drop it when that thread is behind) and cannot change anything: it gets shared
//! references to what was already logged, so `log.bin` is the same with or without one.

use runlog::{EndRecord, LogHeader, TickRecord};

/// Sees a run's records as they are logged (see the module documentation).
pub trait TickObserver {
    /// The header of `log.bin`, before the first tick.
    fn start(&mut self, _header: &LogHeader) {}
    /// One tick's record, as written to `log.bin`.
    fn tick(&mut self, record: &TickRecord);
    /// The end record (final states), after the last tick.
    fn end(&mut self, _end: &EndRecord) {}
}
