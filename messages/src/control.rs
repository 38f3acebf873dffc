//! Agent → coordinator, once per tick: the [`ControlMsg`] (the control, how it was
//! obtained, the plan, the selected players and the phase timings).

use iceoryx2::prelude::ZeroCopySend;

use crate::{MAX_CONTROL, MAX_HORIZON, PROTOCOL_VERSION};

/// A `#[repr(u32)]` enum of wire codes (each variant with its explicit code) and its
/// `from_code` decoder, generated from the one list of variants.
macro_rules! wire_codes {
    ($(#[$meta:meta])* pub enum $name:ident {
        $($(#[$vmeta:meta])* $variant:ident = $code:literal,)+
    }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u32)]
        pub enum $name {
            $($(#[$vmeta])* $variant = $code,)+
        }

        impl $name {
            /// Decodes a wire value.
            pub fn from_code(code: u32) -> Option<Self> {
                match code {
                    $($code => Some(Self::$variant),)+
                    _ => None,
                }
            }
        }
    };
}

wire_codes! {
    /// What a [`ControlMsg`] is.
    pub enum ControlKind {
        /// The agent has created all its ports and waits for tick 0.
        Ready = 0,
        /// A control for [`ControlMsg::tick`].
        Control = 1,
    }
}

wire_codes! {
    /// How the control of a [`ControlMsg`] was obtained: the wire codes of the statuses an
    /// agent reports. The typed status the rest of the system uses is `runlog::AgentStatus`,
    /// which maps to and from these codes; a new status needs a new code here (the next free
    /// number), which [`ControlStatus::from_code`] then decodes.
    pub enum ControlStatus {
        /// The local game converged.
        Converged = 0,
        /// Iteration cap reached; the finite best point was applied
        /// (its residual is no worse than the warm start's).
        MaxIterations = 1,
        /// Time budget exhausted; the finite best point was applied
        /// (its residual is no worse than the warm start's).
        OutOfTime = 2,
        /// The line search stalled; the finite best point was applied
        /// (its residual is no worse than the warm start's).
        LineSearchStalled = 3,
        /// The solve was rejected (see [`ControlStatus::ShiftedPlan`]) and the agent had no
        /// previous plan: the model's safe fallback control (brake / hover) was applied.
        Fallback = 4,
        /// No game was solved: the `none` method's PD controller toward the goal.
        NoGame = 5,
        /// The solve was rejected (error, non-finite values, or not converged with a residual
        /// worse than the warm start's): the agent's previous plan shifted by one step was
        /// applied (the brake/hover fallback, [`ControlStatus::Fallback`], when it had none).
        ShiftedPlan = 6,
        /// The first-order conditions hold but the second-order Nash certificate failed (a
        /// saddle: some player could lower its cost by deviating alone); judged like a
        /// non-converged solve, and here applied (its residual is no worse than the warm
        /// start's).
        Saddle = 7,
    }
}

wire_codes! {
    /// What the agent's safety filter did ([`ControlMsg::filter`]).
    pub enum FilterCode {
        /// No filter in this scenario.
        Off = 0,
        /// The game's control satisfied every constraint.
        Unchanged = 1,
        /// The control is the filter QP's solution.
        Modified = 2,
        /// The QP was infeasible: the braking fallback was published.
        Infeasible = 3,
    }
}

/// Wall-clock durations (nanoseconds, `std::time::Instant`) of the phases of one agent tick.
/// The run log stores it as it arrives (serde: `timings.bin`), so the phases are named once.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[repr(C)]
#[type_name("localgames.v7.PhaseTimings")]
pub struct PhaseTimings {
    /// Idle: from sending the previous control until this tick's [`TickState`](crate::TickState) was read.
    pub wait_tick_ns: u64,
    /// Reading the selected players' plans of the previous tick from the plan blackboard.
    pub wait_neighbours_ns: u64,
    /// Player selection.
    pub selection_ns: u64,
    /// Building the local game (initial states, costs, warm start).
    pub build_ns: u64,
    /// The game solve (or the PD law for method `none`).
    pub solve_ns: u64,
    /// Packing this tick's [`ControlMsg`] (sending it follows immediately).
    pub publish_ns: u64,
    /// CPU time of the agent's thread during the solve (`CLOCK_THREAD_CPUTIME_ID`): with more
    /// agents than cores, `solve_ns - solve_cpu_ns` is time spent preempted.
    pub solve_cpu_ns: u64,
    /// CPU time of the agent's thread from reading the [`TickState`](crate::TickState) until the control was
    /// ready (plan reads, selection, build, solve, filter).
    pub compute_cpu_ns: u64,
    /// The safety filter (0 when it is off).
    pub filter_ns: u64,
    /// [`clock::monotonic_ns`](crate::clock::monotonic_ns) when the agent had read this tick's [`TickState`](crate::TickState) (the same
    /// clock as the coordinator's publish time, so their difference is the wake-up latency).
    pub received_at_ns: u64,
    /// [`clock::monotonic_ns`](crate::clock::monotonic_ns) right before the [`ControlMsg`] was sent.
    pub sent_at_ns: u64,
    /// CPU time of the agent's thread for the whole tick apart from sending the control:
    /// waking up, reading the [`TickState`](crate::TickState), the plan reads and the compute. Summed over the
    /// agents it is the CPU a tick costs on the machine (besides the coordinator's).
    pub tick_cpu_ns: u64,
}

/// The fixed part of a control-service sample (its iceoryx2 user header): everything of a
/// [`ControlMsg`] but the selection, which follows as a slice of exactly `n_selected`
/// [`SelectedPlayer`]s.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("localgames.v7.ControlHeader")]
pub struct ControlHeader {
    /// [`PROTOCOL_VERSION`].
    pub protocol: u32,
    /// A [`ControlKind`] code.
    pub kind: u32,
    /// Sending robot's id.
    pub robot: u32,
    /// A [`ControlStatus`] code.
    pub status: u32,
    /// Tick the control belongs to; the coordinator discards a control of any other tick.
    pub tick: u64,
    /// The run's [`RunSecret`](crate::RunSecret) (the coordinator discards a message without it).
    pub secret: [u64; 2],
    /// Messages this agent has discarded so far (tick states and plan entries without the
    /// run's secret or from another publisher than the coordinator's); the coordinator adds
    /// the last count of each agent to `summary.json` `rejected_messages`.
    pub rejected_inputs: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Newton iterations of the solve.
    pub iterations: u32,
    /// Number of selected players (entries of [`ControlMsg::selected`], and of the sample's
    /// slice: a sample whose slice has another length is rejected).
    pub n_selected: u32,
    /// Robots within the communication radius (the selection's candidates).
    pub n_candidates: u32,
    /// Selected players whose warm start came from their broadcast plan.
    pub n_warm_started: u32,
    /// Infinity norm of the first-order conditions at the returned point (0 for `none`).
    pub residual: f64,
    /// Control to apply over this tick (`control_dim` valid entries), after the safety filter.
    pub control: [f64; MAX_CONTROL],
    /// A [`FilterCode`]: what the safety filter did to the game's control.
    pub filter: u32,
    /// `||control - game control||`, the filter's change (0 unless it modified the control).
    pub filter_change: f64,
    /// From reading the [`TickState`](crate::TickState) until the control was ready (before publishing), ns.
    pub latency_ns: u64,
    /// Phase breakdown of this tick.
    pub timings: PhaseTimings,
    /// Control dimension `m` of [`ControlMsg::plan`].
    pub control_dim: u32,
    /// Number of valid steps in [`ControlMsg::plan`] (the horizon `T`, 0 when there is none).
    pub plan_len: u32,
    /// The agent's planned control trajectory `u_k..u_{k+T-1}`, step-major: the coordinator
    /// writes it into the plan blackboard when it accepts this control.
    pub plan: [[f64; MAX_CONTROL]; MAX_HORIZON],
}

/// One selected player of a [`ControlMsg`] (an element of the control service's slice
/// payload).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("localgames.v7.SelectedPlayer")]
pub struct SelectedPlayer {
    /// The player's robot id.
    pub id: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Its selection score.
    pub score: f64,
}

/// Agent → coordinator, once per tick: the control to apply and how it was obtained. Over
/// shared memory it is one sample of the control service: [`ControlMsg::head`] as the user
/// header and [`ControlMsg::selected`] as the slice payload (at most N - 1 players, the full
/// game's). The header's fields are reachable directly (`msg.robot`) through `Deref`.
#[derive(Debug, Clone)]
pub struct ControlMsg {
    /// The fixed part (`head.n_selected == selected.len()` in every message an agent sends).
    pub head: ControlHeader,
    /// The selected players, most significant first.
    pub selected: Vec<SelectedPlayer>,
}

impl core::ops::Deref for ControlMsg {
    type Target = ControlHeader;
    fn deref(&self) -> &ControlHeader {
        &self.head
    }
}

impl core::ops::DerefMut for ControlMsg {
    fn deref_mut(&mut self) -> &mut ControlHeader {
        &mut self.head
    }
}

impl Default for ControlHeader {
    fn default() -> Self {
        Self::zeroed()
    }
}

impl ControlMsg {
    /// An all-zero message of the current protocol version without players.
    pub fn zeroed() -> Self {
        Self {
            head: ControlHeader::zeroed(),
            selected: Vec::new(),
        }
    }

    /// The `Ready` message robot `robot` sends once every port exists (tick `u64::MAX`).
    pub fn ready(robot: u32) -> Self {
        let mut msg = Self::zeroed();
        msg.kind = ControlKind::Ready as u32;
        msg.robot = robot;
        msg.tick = u64::MAX;
        msg
    }

    /// Resets this message to [`ControlMsg::zeroed`], keeping the selection's buffer.
    pub fn reset(&mut self) {
        self.head = ControlHeader::zeroed();
        self.selected.clear();
    }

    /// Replaces this message by `head` and `selected` (no allocation once the buffer has
    /// grown).
    pub fn assign(&mut self, head: &ControlHeader, selected: &[SelectedPlayer]) {
        self.head = *head;
        self.selected.clear();
        self.selected.extend_from_slice(selected);
    }

    /// Sets the selection (and `n_selected`).
    pub fn set_selection(&mut self, players: impl IntoIterator<Item = (u32, f64)>) {
        self.selected.clear();
        self.selected
            .extend(players.into_iter().map(|(id, score)| SelectedPlayer {
                id,
                reserved: 0,
                score,
            }));
        self.head.n_selected = u32::try_from(self.selected.len()).unwrap_or(u32::MAX);
    }

    /// The ids of the selected players.
    pub fn selected_ids(&self) -> Vec<u32> {
        self.selected.iter().map(|p| p.id).collect()
    }

    /// The selection score of each selected player.
    pub fn selected_scores(&self) -> Vec<f64> {
        self.selected.iter().map(|p| p.score).collect()
    }
}

impl ControlHeader {
    /// An all-zero header of the current protocol version.
    pub fn zeroed() -> Self {
        Self {
            protocol: PROTOCOL_VERSION,
            kind: ControlKind::Control as u32,
            robot: 0,
            status: ControlStatus::Fallback as u32,
            tick: 0,
            secret: [0; 2],
            rejected_inputs: 0,
            reserved: 0,
            iterations: 0,
            n_selected: 0,
            n_candidates: 0,
            n_warm_started: 0,
            residual: 0.0,
            control: [0.0; MAX_CONTROL],
            filter: FilterCode::Off as u32,
            filter_change: 0.0,
            latency_ns: 0,
            timings: PhaseTimings::default(),
            control_dim: 0,
            plan_len: 0,
            plan: [[0.0; MAX_CONTROL]; MAX_HORIZON],
        }
    }

    /// The decoded kind, `None` for an unknown code.
    pub fn kind(&self) -> Option<ControlKind> {
        ControlKind::from_code(self.kind)
    }

    /// The decoded status, `None` for an unknown code.
    pub fn status(&self) -> Option<ControlStatus> {
        ControlStatus::from_code(self.status)
    }
}
