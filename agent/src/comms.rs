//! What a broadcast-mode agent knows about the other robots (`[comms] mode = "broadcast"`).
//!
//! **How a broadcast travels in this simulation.** Each tick every robot "broadcasts" its
//! true state, its last control and its plan. Physically these already travel through the
//! coordinator: the one shared [`TickState`](messages::TickState) sample carries every
//! robot's state and last control (read by all agents, so a tick stays `O(N p)`), and the plan
//! blackboard carries the plans. In broadcast mode the agent still reads that one sample, but
//! passes it through its own channel model ([`Knowledge::receive`], with
//! [`scenario::channel::Channel`]) and keeps only what it *heard*: the planner never sees the
//! rest. Nothing changes on the wire or in the coordinator, and global mode does not run this
//! code at all.
//!
//! **Knowledge.** Its own true state and last control; for every other robot `j` the last
//! broadcast it heard: state, last control, the tick it was sent, and the state of the
//! broadcast before it when that one was heard too (sent one tick earlier; cost evolution
//! needs it). A robot never heard is unknown and never a candidate. A stale entry (nothing
//! heard from `j` this tick) is used as heard, without an age limit: a robot that fell silent
//! is assumed where it last was, which is the conservative choice for collision avoidance and
//! what a real robot without newer data would do. With `[comms] predict = true` (dead
//! reckoning) the planner gets instead every entry heard `a > 0` ticks ago moved forward by
//! `a` steps of the model under its last heard control (at most
//! [`scenario::MAX_PREDICT_TICKS`]), which compensates a known delay to first order; the
//! heard entries themselves (and the previous states of cost evolution) stay as heard. A
//! robot the tick state marks inert (`messages::RobotTick::inert`: dead or unresponsive, so
//! braked by the coordinator) is never extrapolated: it is not moving under its last heard
//! control, and the planner takes it at rest where it was last heard.
//! `planning.comm_radius` still limits the
//! candidates by the last-heard position, so a stale entry of a robot that was leaving the
//! range drops out once its last position is out of range. The goal of a heard robot is the
//! scenario's: every broadcast carries the (constant) goal, so a heard robot's goal is known
//! and equal to the file's; an unknown robot's goal is never used.
//!
//! **Plans.** A plan is part of the broadcast and is heard under the same draw. The
//! blackboard keeps only the plans of the last two ticks, so a plan is used only with
//! `delay_ticks = 0` (heard this tick, sent at `k - 1`): with a delay the neighbours' warm
//! start is zeros. A plan of a robot whose control of that tick was not accepted is not used,
//! as in global mode.
//!
//! **Range.** The broadcast of tick `s` reaches `i` when the sender's and the receiver's true
//! positions at tick `s` are within `planning.comm_radius` (unlimited when absent).
//!
//! **Safety filter.** `[safety]`'s sensing is the robot's own sensors, not communication: the
//! filter keeps seeing the true states of the robots within `sensing_radius`.

use std::collections::VecDeque;

use planner::{Dynamics, Model};
use scenario::channel::Channel;

/// One tick's true data as the coordinator published it.
#[derive(Debug, Clone)]
struct Sample {
    tick: u64,
    states: Vec<f64>,
    controls: Vec<f64>,
    /// Whether robot `j`'s control of the tick before was accepted (its plan is valid).
    reported: Vec<bool>,
}

/// What this tick's receptions did (for the log's debug events and the tests).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Receptions {
    /// Broadcasts heard this tick.
    pub heard: u32,
    /// Broadcasts within range but dropped by the channel.
    pub dropped: u32,
    /// Broadcasts from robots out of range.
    pub out_of_range: u32,
    /// Other robots known (heard at least once).
    pub known: u32,
}

/// The agent's knowledge of all robots (see the module documentation). The slices are
/// robot-major like the tick state; entries of unknown robots are zeros and never read.
#[derive(Debug, Clone)]
pub struct Knowledge {
    me: usize,
    n_robots: usize,
    n: usize,
    m: usize,
    pos_dim: usize,
    radius: Option<f64>,
    channel: Channel,
    /// The last `delay + 1` samples, oldest first.
    history: VecDeque<Sample>,
    /// Known states, `N * n`: own true state, last heard of the others.
    pub states: Vec<f64>,
    /// The state of the heard broadcast before the last one, `N * n` (valid per
    /// [`Knowledge::prev_known`]).
    pub prev_states: Vec<f64>,
    /// Known last controls, `N * m`.
    pub last_controls: Vec<f64>,
    /// Whether robot `j` was ever heard (`known[me]` is true).
    pub known: Vec<bool>,
    /// Whether `prev_states[j]` is `j`'s state one tick before `states[j]`, both heard.
    pub prev_known: Vec<bool>,
    /// Whether `j`'s plan of tick `k - 1` was heard this tick and may be read.
    pub plan_heard: Vec<bool>,
    /// Tick at which `j`'s last heard broadcast was sent.
    pub sent_tick: Vec<Option<u64>>,
    /// This tick's counts.
    pub receptions: Receptions,
    /// Dead reckoning (`[comms] predict`): the model, and the entries moved forward to the
    /// current tick (`N * n`).
    predict: Option<Model>,
    predicted: Vec<f64>,
}

impl Knowledge {
    /// The knowledge of robot `me` among `n_robots` with state/control/position dimensions
    /// `n`, `m`, `pos_dim`, communication radius `radius` (`None`: unlimited) and `channel`.
    pub fn new(
        me: usize,
        n_robots: usize,
        (n, m, pos_dim): (usize, usize, usize),
        radius: Option<f64>,
        channel: Channel,
    ) -> Self {
        let mut known = vec![false; n_robots];
        if let Some(k) = known.get_mut(me) {
            *k = true;
        }
        Self {
            me,
            n_robots,
            n,
            m,
            pos_dim,
            radius,
            channel,
            history: VecDeque::new(),
            states: vec![0.0; n_robots * n],
            prev_states: vec![0.0; n_robots * n],
            last_controls: vec![0.0; n_robots * m],
            known,
            prev_known: vec![false; n_robots],
            plan_heard: vec![false; n_robots],
            sent_tick: vec![None; n_robots],
            receptions: Receptions::default(),
            predict: None,
            predicted: Vec::new(),
        }
    }

    /// With dead reckoning (`[comms] predict`): [`Knowledge::planning_states`] moves every
    /// entry heard `a > 0` ticks ago forward by `min(a, MAX_PREDICT_TICKS)` steps of `model`
    /// under its last heard control.
    pub fn with_prediction(mut self, model: Model) -> Self {
        self.predicted = vec![0.0; self.states.len()];
        self.predict = Some(model);
        self
    }

    /// The states the planner plans with: the entries as heard, or with
    /// [`Knowledge::with_prediction`] moved forward to the current tick.
    pub fn planning_states(&self) -> &[f64] {
        if self.predict.is_some() {
            &self.predicted
        } else {
            &self.states
        }
    }

    /// Takes in tick `tick`'s true data (`states` `N * n`, `controls` `N * m`, `reported[j]`
    /// whether `j`'s control of tick `tick - 1` was accepted, `inert[j]` whether the tick state
    /// marks `j` inert, empty for none) and updates the knowledge with what this robot hears
    /// at `tick`. Own entries are always the true ones; `prev_states`
    /// of the ego is its true state of `tick - 1` when that tick was received.
    pub fn receive(
        &mut self,
        tick: u64,
        states: &[f64],
        controls: &[f64],
        reported: &[bool],
        inert: &[bool],
    ) {
        let (n, m, me) = (self.n, self.m, self.me);
        // Keep the samples a delayed broadcast may still come from (ticks >= tick - delay).
        let depth = usize::try_from(self.channel.delay)
            .unwrap_or(usize::MAX)
            .saturating_add(1);
        let mut sample = if self.history.len() >= depth {
            self.history.pop_front()
        } else {
            None
        }
        .unwrap_or_else(|| Sample {
            tick,
            states: Vec::new(),
            controls: Vec::new(),
            reported: Vec::new(),
        });
        sample.tick = tick;
        sample.states.clear();
        sample.states.extend_from_slice(states);
        sample.controls.clear();
        sample.controls.extend_from_slice(controls);
        sample.reported.clear();
        sample.reported.extend_from_slice(reported);
        self.history.push_back(sample);
        while self
            .history
            .front()
            .is_some_and(|s| s.tick.saturating_add(self.channel.delay) < tick)
        {
            self.history.pop_front();
        }

        // Own entry: the true state (and the true previous one if that tick was received).
        let own_prev = self
            .sent_tick
            .get(me)
            .copied()
            .flatten()
            .is_some_and(|t| t + 1 == tick);
        let (s_me, c_me) = (me * n..(me + 1) * n, me * m..(me + 1) * m);
        if own_prev {
            let (prev, cur) = (
                &mut self.prev_states[s_me.clone()],
                &self.states[s_me.clone()],
            );
            prev.copy_from_slice(cur);
        }
        self.prev_known[me] = own_prev;
        self.states[s_me.clone()].copy_from_slice(&states[s_me]);
        self.last_controls[c_me.clone()].copy_from_slice(&controls[c_me]);
        self.sent_tick[me] = Some(tick);

        let mut r = Receptions::default();
        self.plan_heard.fill(false);
        let sent = self
            .channel
            .sent_at(tick)
            .and_then(|s| self.history.iter().find(|x| x.tick == s));
        for j in (0..self.n_robots).filter(|&j| j != me) {
            // Unless heard below, the entry is stale: its state is no longer one tick after
            // its `prev_states` relative to the ego's, so cost evolution must not use it.
            self.prev_known[j] = false;
            let Some(s) = sent else { continue };
            let (sj, sm) = (j * n..(j + 1) * n, j * m..(j + 1) * m);
            if !within(
                self.radius,
                self.pos_dim,
                &s.states[me * n..(me + 1) * n],
                &s.states[sj.clone()],
            ) {
                r.out_of_range += 1;
                continue;
            }
            if self.channel.dropped(s.tick, j, me) {
                r.dropped += 1;
                continue;
            }
            r.heard += 1;
            let consecutive = self.sent_tick[j].is_some_and(|t| t + 1 == s.tick);
            if consecutive {
                let (prev, cur) = (&mut self.prev_states[sj.clone()], &self.states[sj.clone()]);
                prev.copy_from_slice(cur);
            }
            self.prev_known[j] = consecutive;
            self.states[sj.clone()].copy_from_slice(&s.states[sj]);
            self.last_controls[sm.clone()].copy_from_slice(&s.controls[sm]);
            self.sent_tick[j] = Some(s.tick);
            self.known[j] = true;
            // The blackboard holds the plans of tick `tick - 1` only (see the module docs).
            self.plan_heard[j] =
                self.channel.delay == 0 && s.reported.get(j).copied() == Some(true);
        }
        r.known = self.known.iter().filter(|&&k| k).count() as u32 - 1;
        self.receptions = r;
        if let Some(model) = &self.predict {
            self.predicted.copy_from_slice(&self.states);
            let mut next = [0.0; planner::selection::MAX_STATE_DIM];
            let moving = |j: usize| inert.get(j).copied() != Some(true);
            for j in (0..self.n_robots).filter(|&j| j != me && self.known[j] && moving(j)) {
                let age = self.sent_tick[j].map_or(0, |s| tick.saturating_sub(s));
                let x = &mut self.predicted[j * n..(j + 1) * n];
                let u = &self.last_controls[j * m..(j + 1) * m];
                for _ in 0..age.min(scenario::MAX_PREDICT_TICKS) {
                    model.step(x, u, &mut next[..n]);
                    x.copy_from_slice(&next[..n]);
                }
            }
        }
    }
}

fn within(radius: Option<f64>, pd: usize, a: &[f64], b: &[f64]) -> bool {
    let Some(r) = radius else { return true };
    let d2: f64 = (0..pd).map(|c| (a[c] - b[c]).powi(2)).sum();
    d2.sqrt() <= r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planning::{Heard, LocalPlanner, TickInput, no_plans};
    use scenario::Scenario;

    const N: usize = 4;
    const DIMS: (usize, usize, usize) = (4, 2, 2);

    /// Tick `k`'s states: robot `j` at `(j + k / 10, 0)` moving at 1 m/s.
    fn states(k: u64) -> Vec<f64> {
        (0..N)
            .flat_map(|j| [j as f64 + k as f64 / 10.0, 0.0, 1.0, 0.0])
            .collect()
    }
    fn controls(k: u64) -> Vec<f64> {
        (0..N).flat_map(|j| [k as f64, j as f64]).collect()
    }

    fn knowledge(drop: f64, delay: u64, radius: Option<f64>) -> Knowledge {
        Knowledge::new(
            0,
            N,
            DIMS,
            radius,
            Channel {
                seed: 9,
                drop,
                delay,
            },
        )
    }

    fn feed(kn: &mut Knowledge, k: u64) {
        kn.receive(k, &states(k), &controls(k), &[true; N], &[]);
    }

    #[test]
    fn lossless_channel_knows_everyone_as_it_is() {
        let mut kn = knowledge(0.0, 0, None);
        feed(&mut kn, 0);
        assert_eq!(kn.known, vec![true; N]);
        assert_eq!(kn.prev_known, vec![false; N]);
        assert_eq!(kn.states, states(0));
        assert_eq!(kn.last_controls, controls(0));
        feed(&mut kn, 1);
        assert_eq!(kn.states, states(1));
        assert_eq!(kn.prev_states, states(0));
        assert_eq!(kn.prev_known, vec![true; N]);
        assert_eq!(kn.plan_heard[1..], [true; N - 1]);
        assert_eq!(
            kn.receptions,
            Receptions {
                heard: 3,
                dropped: 0,
                out_of_range: 0,
                known: 3
            }
        );
    }

    #[test]
    fn dropped_broadcasts_leave_stale_entries_and_unknown_robots() {
        let ch = Channel {
            seed: 9,
            drop: 0.5,
            delay: 0,
        };
        let mut kn = knowledge(0.5, 0, None);
        let mut last_heard: Vec<Option<u64>> = vec![None; N];
        for k in 0..40 {
            feed(&mut kn, k);
            let (n, m) = (DIMS.0, DIMS.1);
            assert_eq!(kn.states[..n], states(k)[..n], "own state is always true");
            for (j, heard_at) in last_heard.iter_mut().enumerate().skip(1) {
                let heard_now = !ch.dropped(k, j, 0);
                if heard_now {
                    *heard_at = Some(k);
                }
                assert_eq!(kn.known[j], heard_at.is_some(), "robot {j} tick {k}");
                assert_eq!(kn.plan_heard[j], heard_now);
                assert_eq!(kn.sent_tick[j], *heard_at);
                if let Some(t) = *heard_at {
                    // The stale entry is the state and control of the tick it was heard.
                    assert_eq!(kn.states[j * n..(j + 1) * n], states(t)[j * n..(j + 1) * n]);
                    assert_eq!(
                        kn.last_controls[j * m..(j + 1) * m],
                        controls(t)[j * m..(j + 1) * m]
                    );
                }
                let pair = heard_now && k > 0 && !ch.dropped(k - 1, j, 0);
                assert_eq!(kn.prev_known[j], pair, "robot {j} tick {k}");
                if pair {
                    assert_eq!(
                        kn.prev_states[j * n..(j + 1) * n],
                        states(k - 1)[j * n..(j + 1) * n]
                    );
                }
            }
            let r = kn.receptions;
            assert_eq!(r.heard + r.dropped, N as u32 - 1);
        }
    }

    #[test]
    fn delay_hears_the_broadcast_of_k_minus_d_and_no_plans() {
        let mut kn = knowledge(0.0, 2, None);
        feed(&mut kn, 0);
        feed(&mut kn, 1);
        assert_eq!(kn.known, [true, false, false, false]);
        assert_eq!(kn.receptions.heard, 0);
        for k in 2..6 {
            feed(&mut kn, k);
            let (now, sent) = (states(k), states(k - 2));
            assert_eq!(kn.states[..4], now[..4]);
            assert_eq!(kn.states[4..], sent[4..]);
            assert_eq!(kn.sent_tick[1], Some(k - 2));
            assert!(kn.plan_heard.iter().all(|&p| !p));
            assert_eq!(kn.prev_known[1], k >= 3);
        }
    }

    #[test]
    fn radius_is_checked_at_the_sending_tick() {
        // Robots 1, 2, 3 are 1, 2, 3 m from robot 0 (the offsets do not change with k).
        let mut kn = knowledge(0.0, 0, Some(2.0));
        feed(&mut kn, 0);
        assert_eq!(kn.known, [true, true, true, false]);
        assert_eq!(kn.receptions.out_of_range, 1);
    }

    #[test]
    fn prediction_moves_stale_entries_forward_under_the_last_control() {
        // Double integrator, dt = 0.1: a robot heard 2 ticks ago at x with velocity v and
        // last control a is predicted at x + 2 dt v + (2 dt)^2 / 2 a (the exact discretization
        // under a held control), its velocity v + 2 dt a; fresh entries stay as heard.
        let model = scenario::ModelKind::DoubleIntegrator.model(0.1);
        let mut kn = knowledge(0.0, 2, None).with_prediction(model);
        for k in 0..4 {
            feed(&mut kn, k);
        }
        let (heard, now) = (states(1), states(3));
        let p = kn.planning_states();
        assert_eq!(p[..4], now[..4], "own state is the true one");
        let (t, a) = (0.2, controls(1));
        for j in 1..N {
            let x = &heard[j * 4..(j + 1) * 4];
            let (ax, ay) = (a[j * 2], a[j * 2 + 1]);
            let want = [
                x[0] + t * x[2] + t * t / 2.0 * ax,
                x[1] + t * x[3] + t * t / 2.0 * ay,
                x[2] + t * ax,
                x[3] + t * ay,
            ];
            for c in 0..4 {
                assert!(
                    (p[j * 4 + c] - want[c]).abs() < 1e-12,
                    "robot {j}: {:?} vs {want:?}",
                    &p[j * 4..j * 4 + 4]
                );
            }
        }
        // The heard entries themselves are untouched.
        assert_eq!(kn.states[4..], heard[4..]);

        // A robot marked inert is taken where it was heard, not moved under its control.
        let mut inert = vec![false; N];
        inert[2] = true;
        kn.receive(4, &states(4), &controls(4), &[true; N], &inert);
        let (heard, p) = (states(2), kn.planning_states());
        assert_eq!(p[8..12], heard[8..12], "inert robot 2 not extrapolated");
        assert_ne!(p[4..8], heard[4..8], "robot 1 still is");
    }

    fn grid(method: &str) -> Result<Scenario, Box<dyn std::error::Error>> {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/grid3x3.toml");
        let mut s = Scenario::load(&path)?;
        s.apply(&scenario::Overrides {
            method: Some(method.parse()?),
            ..Default::default()
        })?;
        s.planning.horizon = 8;
        Ok(s.resolve())
    }

    /// Plans robot 0 for two ticks in global mode and through a knowledge table with channel
    /// `ch`; returns both outputs of the second tick.
    fn two_ticks(
        s: &Scenario,
        ch: Channel,
    ) -> Result<
        (
            crate::planning::TickOutput,
            crate::planning::TickOutput,
            Knowledge,
        ),
        Box<dyn std::error::Error>,
    > {
        let nr = s.n_robots();
        let x0: Vec<f64> = (0..nr).flat_map(|i| s.start_state(i)).collect();
        // Tick 1: everyone moved a little toward the centre.
        let x1: Vec<f64> = x0
            .chunks(4)
            .flat_map(|x| [x[0] * 0.98, x[1] * 0.98, -0.2 * x[0], -0.2 * x[1]])
            .collect();
        let u = vec![0.1; nr * 2];
        let mut global = LocalPlanner::new(s, 0)?;
        let mut local = LocalPlanner::new(s, 0)?;
        let mut kn = Knowledge::new(0, nr, (4, 2, 2), s.planning.comm_radius, ch);
        let mut outs = Vec::new();
        for (k, x, prev) in [(0u64, &x0, None), (1, &x1, Some(&x0[..]))] {
            let g = global.plan(&TickInput {
                tick: k,
                states: x,
                last_controls: &u,
                prev_states: prev,
                plans: &no_plans,
                heard: None,
                inert: &[],
            })?;
            kn.receive(k, x, &u, &vec![true; nr], &[]);
            let l = local.plan(&TickInput {
                tick: k,
                states: &kn.states,
                last_controls: &kn.last_controls,
                prev_states: Some(&kn.prev_states),
                plans: &no_plans,
                heard: Some(Heard {
                    known: &kn.known,
                    prev_known: &kn.prev_known,
                    sensed_states: x,
                }),
                inert: &[],
            })?;
            outs.push((g, l));
        }
        let (g, l) = outs.pop().ok_or("no output")?;
        Ok((g, l, kn))
    }

    #[test]
    fn lossless_broadcast_plans_exactly_like_global() -> Result<(), Box<dyn std::error::Error>> {
        // Cost evolution uses the previous states too.
        for method in ["ce", "cbf", "jacobian"] {
            let s = grid(method)?;
            let ch = Channel {
                seed: 1,
                drop: 0.0,
                delay: 0,
            };
            let (g, l, _) = two_ticks(&s, ch)?;
            assert_eq!(g.selected, l.selected, "{method}");
            assert_eq!(g.candidates, l.candidates);
            assert_eq!(g.control, l.control);
        }
        Ok(())
    }

    #[test]
    fn only_heard_robots_are_candidates() -> Result<(), Box<dyn std::error::Error>> {
        let s = grid("nn")?;
        // Nothing ever heard: a game of the ego alone.
        let deaf = Channel {
            seed: 1,
            drop: 1.0,
            delay: 0,
        };
        let (_, l, kn) = two_ticks(&s, deaf)?;
        assert_eq!(kn.known.iter().filter(|&&k| k).count(), 1);
        assert_eq!(l.candidates, 0);
        assert!(l.selected.is_empty());
        // Half the links lost: the candidates are exactly the robots heard at least once.
        let lossy = Channel {
            seed: 3,
            drop: 0.5,
            delay: 0,
        };
        let (_, l, kn) = two_ticks(&s, lossy)?;
        let known: Vec<u32> = (1..s.n_robots() as u32)
            .filter(|&j| kn.known[j as usize])
            .collect();
        assert_eq!(l.candidates as usize, known.len());
        assert!(l.selected.iter().all(|(j, _)| known.contains(j)));
        assert!(
            known.len() < s.n_robots() - 1,
            "seed 3 should lose some robot"
        );
        Ok(())
    }
}
