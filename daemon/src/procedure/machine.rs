//! The replicate state machine, sans IO: states, events in, commands out, every transition
//! timestamped.
//!
//! prepare → await-load → settle → tare → spin-up → collect → stopping → await-stable → record →
//! done, or aborted from any active state. The machine never touches a device or a clock: the
//! driver ([`super::driver`]) feeds it [`Event`]s with the time they happened and executes the
//! [`Command`]s it returns, after committing the [`Transition`] that came with them.
//!
//! With an [`ArchWatch`] ([`Replicate::with_arch_watch`]) the machine also judges the balance
//! readings of the collection ([`Event::Weighed`]); an arch/stall alarm is a transition from
//! `collect` to `collect` whose reason is the alarm, committed like any other, and is kept
//! ([`Replicate::alarms`]) for the run's record.

use super::arch::{ArchAlarm, ArchWatch};
use rig_config::campaign::{LoadDetection, ProcedureSpec};
use rig_config::treatment::Treatment;
use serde::Serialize;

/// A state of one replicate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum State {
    /// Not started yet.
    Prepare,
    /// Waiting for the operator to load the charge (or the load cell to see it).
    AwaitLoad,
    /// Letting the bed settle (countdown).
    Settle,
    /// Reading the empty collection pan's stable mass.
    Tare,
    /// Vibration motor started, waiting for it to reach the treatment's speed.
    SpinUp,
    /// Metering wheel and vibration running, collecting for exactly the collection time.
    Collect,
    /// Motor and wheel being stopped.
    Stopping,
    /// Waiting for a stable balance reading.
    AwaitStable,
    /// Writing the run's record.
    Record,
    /// Finished and recorded.
    Done,
    /// Aborted (motor stopped first).
    Aborted,
}

impl State {
    /// The name stored in the database.
    pub fn as_str(self) -> &'static str {
        match self {
            State::Prepare => "prepare",
            State::AwaitLoad => "await-load",
            State::Settle => "settle",
            State::Tare => "tare",
            State::SpinUp => "spin-up",
            State::Collect => "collect",
            State::Stopping => "stopping",
            State::AwaitStable => "await-stable",
            State::Record => "record",
            State::Done => "done",
            State::Aborted => "aborted",
        }
    }

    /// Done or aborted?
    pub fn is_terminal(self) -> bool {
        matches!(self, State::Done | State::Aborted)
    }

    /// Is a motor or the metering wheel possibly running in this state?
    pub fn drives_running(self) -> bool {
        matches!(self, State::SpinUp | State::Collect | State::Stopping)
    }
}

/// Something that happened, as the driver saw it.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// Begin the replicate.
    Start,
    /// Time has passed; the machine checks its deadline.
    Tick,
    /// The operator confirmed the hopper is loaded.
    LoadConfirmed,
    /// The hopper load cell reads this much, kg.
    HopperMass {
        /// Reading, kg.
        kg: f64,
    },
    /// A stable balance reading for the tare, g.
    TareRead {
        /// Reading, g.
        mass_g: f64,
    },
    /// A balance reading during the collection (stable or not): `mass_g` at `t_s` on the
    /// driver's clock. Ends the collection when it is due, as [`Event::Tick`] does.
    Weighed {
        /// When it was read, s.
        t_s: f64,
        /// Reading, g.
        mass_g: f64,
    },
    /// The vibration motor's closed loop reached its speed.
    SpeedReached {
        /// Speed, r/min.
        rpm: f64,
    },
    /// Motor and wheel report stopped.
    DrivesStopped,
    /// A stable balance reading after the run, g.
    BalanceStable {
        /// Reading, g.
        mass_g: f64,
    },
    /// The record was written.
    Recorded,
    /// Abort (operator, pause-now, device fault, timeout); the reason is stored.
    Abort {
        /// Why.
        reason: String,
    },
}

/// Something the driver must do.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Ask the operator to load the charge and confirm.
    PromptLoad {
        /// Charge, kg.
        charge_kg: f64,
    },
    /// Watch the hopper load cell until it reads at least `min_kg`.
    WatchHopper {
        /// Threshold, kg.
        min_kg: f64,
    },
    /// Read a stable balance reading for the tare.
    ReadTare,
    /// Start the vibration motor at this speed (closed loop).
    StartVibration {
        /// Set point, r/min.
        rpm: f64,
    },
    /// Start recording balance and accelerometer.
    StartCapture,
    /// Start the metering wheel.
    StartMetering {
        /// Set point, r/min.
        rpm: f64,
    },
    /// Stop the vibration motor.
    StopVibration,
    /// Stop the metering wheel.
    StopMetering,
    /// Stop recording.
    StopCapture,
    /// Wait for a stable balance reading.
    AwaitStableBalance,
    /// Write the run's record.
    Record,
}

/// A state change with the time it happened (the driver's clock, s).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Transition {
    /// Sequence number within the run, from 0.
    pub seq: u32,
    /// State left.
    pub from: State,
    /// State entered.
    pub to: State,
    /// When, s on the driver's clock.
    pub t_s: f64,
    /// Why, for aborts and timeouts.
    pub reason: Option<String>,
}

/// What one event produced: at most one transition, and commands to run after committing it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Step {
    /// The state change, if any.
    pub transition: Option<Transition>,
    /// Commands, in order.
    pub commands: Vec<Command>,
}

/// What the machine measured by the end of a replicate.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Measurements {
    /// Stable tare reading, g.
    pub tare_g: Option<f64>,
    /// Stable final reading, g.
    pub final_g: Option<f64>,
    /// Speed at lock, r/min.
    pub lock_speed_rpm: Option<f64>,
    /// Hopper load-cell reading when loading was detected, kg.
    pub hopper_charge_kg: Option<f64>,
    /// Collection start, s.
    pub collect_start_s: Option<f64>,
    /// Collection end, s.
    pub collect_end_s: Option<f64>,
}

impl Measurements {
    /// Discharged mass: stable final minus tare, g.
    pub fn discharged_g(&self) -> Option<f64> {
        Some(self.final_g? - self.tare_g?)
    }
}

/// One replicate's state machine.
#[derive(Debug, Clone)]
pub struct Replicate {
    treatment: Treatment,
    procedure: ProcedureSpec,
    state: State,
    seq: u32,
    deadline_s: Option<f64>,
    measurements: Measurements,
    abort_reason: Option<String>,
    watch: Option<ArchWatch>,
    alarms: Vec<ArchAlarm>,
}

impl Replicate {
    /// A replicate of `treatment` under `procedure`, in [`State::Prepare`].
    pub fn new(treatment: Treatment, procedure: ProcedureSpec) -> Self {
        Self {
            treatment,
            procedure,
            state: State::Prepare,
            seq: 0,
            deadline_s: None,
            measurements: Measurements::default(),
            abort_reason: None,
            watch: None,
            alarms: Vec::new(),
        }
    }

    /// Judge the collection's balance readings with `watch` (see the module docs).
    pub fn with_arch_watch(mut self, watch: ArchWatch) -> Self {
        self.watch = Some(watch);
        self
    }

    /// The arch/stall alarms raised so far (one at most per collection).
    pub fn alarms(&self) -> &[ArchAlarm] {
        &self.alarms
    }

    /// The collection's watch, if it has one.
    pub fn arch_watch(&self) -> Option<&ArchWatch> {
        self.watch.as_ref()
    }

    /// Current state.
    pub fn state(&self) -> State {
        self.state
    }

    /// The treatment.
    pub fn treatment(&self) -> &Treatment {
        &self.treatment
    }

    /// The procedure settings.
    pub fn procedure(&self) -> &ProcedureSpec {
        &self.procedure
    }

    /// When the current state times out or ends (settle countdown, collection end), s.
    pub fn deadline_s(&self) -> Option<f64> {
        self.deadline_s
    }

    /// What was measured so far.
    pub fn measurements(&self) -> &Measurements {
        &self.measurements
    }

    /// Why it was aborted, if it was.
    pub fn abort_reason(&self) -> Option<&str> {
        self.abort_reason.as_deref()
    }

    fn go(&mut self, to: State, t_s: f64, reason: Option<String>, commands: Vec<Command>) -> Step {
        let transition = Transition {
            seq: self.seq,
            from: self.state,
            to,
            t_s,
            reason,
        };
        self.seq += 1;
        self.state = to;
        Step {
            transition: Some(transition),
            commands,
        }
    }

    fn abort(&mut self, t_s: f64, reason: String) -> Step {
        // Motor first, then the wheel, then the recording.
        let commands = if self.state.drives_running() {
            vec![
                Command::StopVibration,
                Command::StopMetering,
                Command::StopCapture,
            ]
        } else {
            // Nothing should run, but stopping an idle motor is harmless and makes sure.
            vec![Command::StopVibration, Command::StopMetering]
        };
        self.abort_reason = Some(reason.clone());
        self.deadline_s = None;
        self.go(State::Aborted, t_s, Some(reason), commands)
    }

    fn start_collect(&mut self, t_s: f64) -> Step {
        self.measurements.collect_start_s = Some(t_s);
        if let Some(w) = self.watch.as_mut() {
            w.start(t_s, self.measurements.tare_g.unwrap_or(0.0));
        }
        self.deadline_s = Some(t_s + self.procedure.collect_s);
        self.go(
            State::Collect,
            t_s,
            None,
            vec![
                Command::StartCapture,
                Command::StartMetering {
                    rpm: self.procedure.metering_speed_rpm,
                },
            ],
        )
    }

    fn due(&self, t_s: f64) -> bool {
        self.deadline_s.is_some_and(|d| t_s >= d - 1e-9)
    }

    /// Feed one event that happened at `t_s`; returns the transition (commit it first) and the
    /// commands to execute. Events that make no sense in the current state change nothing.
    pub fn handle(&mut self, t_s: f64, event: Event) -> Step {
        if self.state.is_terminal() {
            return Step::default();
        }
        if let Event::Abort { reason } = event {
            return self.abort(t_s, reason);
        }
        match (self.state, event) {
            (State::Prepare, Event::Start) => {
                let charge_kg = self.procedure.charge_kg;
                let command = match self.procedure.load {
                    LoadDetection::Confirm => Command::PromptLoad { charge_kg },
                    LoadDetection::LoadCell => Command::WatchHopper {
                        min_kg: charge_kg * self.procedure.load_fraction,
                    },
                };
                self.go(State::AwaitLoad, t_s, None, vec![command])
            }
            (State::AwaitLoad, Event::LoadConfirmed) => {
                self.deadline_s = Some(t_s + self.procedure.settle_s);
                self.go(State::Settle, t_s, None, vec![])
            }
            (State::AwaitLoad, Event::HopperMass { kg })
                if self.procedure.load == LoadDetection::LoadCell
                    && kg >= self.procedure.charge_kg * self.procedure.load_fraction =>
            {
                self.measurements.hopper_charge_kg = Some(kg);
                self.deadline_s = Some(t_s + self.procedure.settle_s);
                self.go(State::Settle, t_s, None, vec![])
            }
            (State::Settle, Event::Tick) if self.due(t_s) => {
                self.deadline_s = None;
                self.go(State::Tare, t_s, None, vec![Command::ReadTare])
            }
            (State::Tare, Event::TareRead { mass_g }) if mass_g.is_finite() => {
                self.measurements.tare_g = Some(mass_g);
                if self.treatment.vibrates() {
                    self.deadline_s = Some(t_s + self.procedure.spinup_timeout_s);
                    self.go(
                        State::SpinUp,
                        t_s,
                        None,
                        vec![Command::StartVibration {
                            rpm: self.treatment.speed_rpm,
                        }],
                    )
                } else {
                    self.start_collect(t_s)
                }
            }
            (State::SpinUp, Event::SpeedReached { rpm }) => {
                self.measurements.lock_speed_rpm = Some(rpm);
                self.start_collect(t_s)
            }
            (State::SpinUp, Event::Tick) if self.due(t_s) => {
                let reason = format!(
                    "motor did not reach {:.0} r/min within {} s",
                    self.treatment.speed_rpm, self.procedure.spinup_timeout_s
                );
                self.abort(t_s, reason)
            }
            (State::Collect, Event::Tick | Event::Weighed { .. }) if self.due(t_s) => {
                self.measurements.collect_end_s = Some(t_s);
                self.deadline_s = None;
                self.go(
                    State::Stopping,
                    t_s,
                    None,
                    vec![
                        Command::StopVibration,
                        Command::StopMetering,
                        Command::StopCapture,
                    ],
                )
            }
            (State::Collect, Event::Weighed { t_s: at, mass_g }) => {
                let alarm = self.watch.as_mut().and_then(|w| w.observe(at, mass_g));
                match alarm {
                    Some(a) => {
                        let reason = a.message();
                        self.alarms.push(a);
                        self.go(State::Collect, t_s, Some(reason), vec![])
                    }
                    None => Step::default(),
                }
            }
            (State::Stopping, Event::DrivesStopped) => {
                self.deadline_s = Some(t_s + self.procedure.stable_timeout_s);
                self.go(
                    State::AwaitStable,
                    t_s,
                    None,
                    vec![Command::AwaitStableBalance],
                )
            }
            (State::AwaitStable, Event::BalanceStable { mass_g }) if mass_g.is_finite() => {
                self.measurements.final_g = Some(mass_g);
                self.deadline_s = None;
                self.go(State::Record, t_s, None, vec![Command::Record])
            }
            (State::AwaitStable, Event::Tick) if self.due(t_s) => {
                let reason = format!(
                    "balance not stable within {} s",
                    self.procedure.stable_timeout_s
                );
                self.abort(t_s, reason)
            }
            (State::Record, Event::Recorded) => self.go(State::Done, t_s, None, vec![]),
            _ => Step::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rig_config::treatment::study_treatments;

    fn proc() -> ProcedureSpec {
        ProcedureSpec::default()
    }

    fn to(step: &Step) -> State {
        step.transition
            .as_ref()
            .map(|t| t.to)
            .unwrap_or(State::Prepare)
    }

    #[test]
    fn full_replicate_in_order() {
        let mut m = Replicate::new(study_treatments()[0].clone(), proc());
        let s = m.handle(0.0, Event::Start);
        assert_eq!(s.commands, vec![Command::PromptLoad { charge_kg: 1.0 }]);
        assert_eq!(to(&m.handle(5.0, Event::LoadConfirmed)), State::Settle);
        assert_eq!(m.deadline_s(), Some(155.0));
        assert!(m.handle(100.0, Event::Tick).transition.is_none());
        let s = m.handle(155.0, Event::Tick);
        assert_eq!(s.commands, vec![Command::ReadTare]);
        let s = m.handle(156.0, Event::TareRead { mass_g: 1.5 });
        assert_eq!(to(&s), State::SpinUp);
        assert_eq!(s.commands, vec![Command::StartVibration { rpm: 3500.0 }]);
        let s = m.handle(157.0, Event::SpeedReached { rpm: 3495.0 });
        assert_eq!(to(&s), State::Collect);
        assert_eq!(m.deadline_s(), Some(187.0));
        assert!(m.handle(186.9, Event::Tick).transition.is_none());
        let s = m.handle(187.0, Event::Tick);
        assert_eq!(s.commands[0], Command::StopVibration);
        assert_eq!(
            to(&m.handle(188.0, Event::DrivesStopped)),
            State::AwaitStable
        );
        let s = m.handle(190.0, Event::BalanceStable { mass_g: 568.3 });
        assert_eq!(s.commands, vec![Command::Record]);
        assert_eq!(to(&m.handle(190.1, Event::Recorded)), State::Done);
        let meas = m.measurements();
        assert!((meas.discharged_g().unwrap() - 566.8).abs() < 1e-9);
        assert_eq!(
            meas.collect_end_s.unwrap() - meas.collect_start_s.unwrap(),
            30.0
        );
        assert!(m
            .handle(200.0, Event::Abort { reason: "x".into() })
            .transition
            .is_none());
    }

    #[test]
    fn transitions_are_numbered_and_timed() {
        let mut m = Replicate::new(study_treatments()[2].clone(), proc());
        let a = m.handle(1.0, Event::Start).transition.unwrap();
        let b = m.handle(2.0, Event::LoadConfirmed).transition.unwrap();
        assert_eq!(
            (a.seq, a.from, a.to, a.t_s),
            (0, State::Prepare, State::AwaitLoad, 1.0)
        );
        assert_eq!(
            (b.seq, b.from, b.to, b.t_s),
            (1, State::AwaitLoad, State::Settle, 2.0)
        );
        m.handle(152.0, Event::Tick);
        // No vibration: straight from tare to collect, no motor start.
        let s = m.handle(153.0, Event::TareRead { mass_g: 0.0 });
        assert_eq!(to(&s), State::Collect);
        assert!(!s
            .commands
            .iter()
            .any(|c| matches!(c, Command::StartVibration { .. })));
    }

    #[test]
    fn abort_stops_the_motor_first_in_every_state() {
        let events = [
            Event::Start,
            Event::LoadConfirmed,
            Event::Tick,
            Event::TareRead { mass_g: 0.0 },
            Event::SpeedReached { rpm: 3500.0 },
            Event::Tick,
            Event::DrivesStopped,
        ];
        for n in 0..=events.len() {
            let mut m = Replicate::new(study_treatments()[0].clone(), proc());
            let mut t = 0.0;
            for e in events.iter().take(n) {
                t += 200.0;
                m.handle(t, e.clone());
            }
            let before = m.state();
            let s = m.handle(
                t + 1.0,
                Event::Abort {
                    reason: "operator".into(),
                },
            );
            let tr = s.transition.unwrap();
            assert_eq!(tr.from, before);
            assert_eq!(tr.to, State::Aborted);
            assert_eq!(tr.reason.as_deref(), Some("operator"));
            assert_eq!(s.commands[0], Command::StopVibration, "after {n} events");
            assert_eq!(m.abort_reason(), Some("operator"));
        }
    }

    #[test]
    fn timeouts_abort() {
        let mut m = Replicate::new(study_treatments()[1].clone(), proc());
        m.handle(0.0, Event::Start);
        m.handle(0.0, Event::LoadConfirmed);
        m.handle(150.0, Event::Tick);
        m.handle(151.0, Event::TareRead { mass_g: 0.0 });
        let s = m.handle(161.0, Event::Tick);
        assert_eq!(to(&s), State::Aborted);
        assert!(s.transition.unwrap().reason.unwrap().contains("1750"));
    }

    #[test]
    fn load_cell_needs_the_charge() {
        let p = ProcedureSpec {
            load: LoadDetection::LoadCell,
            ..proc()
        };
        let mut m = Replicate::new(study_treatments()[0].clone(), p);
        let s = m.handle(0.0, Event::Start);
        assert_eq!(s.commands, vec![Command::WatchHopper { min_kg: 0.95 }]);
        assert!(m
            .handle(1.0, Event::HopperMass { kg: 0.5 })
            .transition
            .is_none());
        // A confirmation is not what a load-cell set-up waits for... but it is accepted as the
        // operator's override.
        assert_eq!(
            to(&m.handle(2.0, Event::HopperMass { kg: 1.01 })),
            State::Settle
        );
        assert_eq!(m.measurements().hopper_charge_kg, Some(1.01));
    }

    #[test]
    fn an_arch_alarm_is_a_collect_transition_and_the_collection_still_ends_on_time() {
        use crate::procedure::arch::{ArchRule, ArchWatch};
        use sim_twin::twin::rom::{Rom, RomInput};
        let t = study_treatments()[2].clone();
        let watch = ArchWatch::new(
            Rom::table_14(),
            RomInput::new(30.0, 0.0, 0.0, 0.0),
            ArchRule::STANDARD,
        );
        let mut m = Replicate::new(t, proc()).with_arch_watch(watch);
        m.handle(0.0, Event::Start);
        m.handle(1.0, Event::LoadConfirmed);
        m.handle(151.0, Event::Tick);
        assert_eq!(
            to(&m.handle(152.0, Event::TareRead { mass_g: 3.0 })),
            State::Collect
        );
        // The balance stays at the tare: nothing flows. From 5 s in, the alarm, once.
        let mut alarms = Vec::new();
        for i in 1..300 {
            let now = 152.0 + f64::from(i) * 0.1;
            let s = m.handle(
                now,
                Event::Weighed {
                    t_s: now,
                    mass_g: 3.0,
                },
            );
            if let Some(tr) = s.transition {
                assert!(s.commands.is_empty(), "an alarm stops nothing");
                alarms.push(tr);
            }
        }
        assert_eq!(alarms.len(), 1, "{alarms:?}");
        let tr = &alarms[0];
        assert_eq!(
            (tr.from, tr.to, tr.seq),
            (State::Collect, State::Collect, 4)
        );
        assert!((tr.t_s - 157.0).abs() < 1e-6, "{tr:?}");
        assert!(tr
            .reason
            .as_deref()
            .unwrap_or("")
            .starts_with("arch/stall alarm 5.0 s"));
        assert_eq!(m.alarms().len(), 1);
        // The reading at the deadline ends the collection, alarm or not.
        let s = m.handle(
            182.0,
            Event::Weighed {
                t_s: 182.0,
                mass_g: 3.0,
            },
        );
        assert_eq!(to(&s), State::Stopping);
        assert_eq!(m.measurements().collect_end_s, Some(182.0));
        // Without a watch, readings only end the collection.
        let mut plain = Replicate::new(study_treatments()[2].clone(), proc());
        plain.handle(0.0, Event::Start);
        plain.handle(1.0, Event::LoadConfirmed);
        plain.handle(151.0, Event::Tick);
        plain.handle(152.0, Event::TareRead { mass_g: 3.0 });
        let quiet = (1..300).all(|i| {
            let now = 152.0 + f64::from(i) * 0.1;
            let e = Event::Weighed {
                t_s: now,
                mass_g: 3.0,
            };
            plain.handle(now, e).transition.is_none()
        });
        assert!(quiet && plain.alarms().is_empty());
    }

    #[test]
    fn irrelevant_events_are_ignored() {
        let mut m = Replicate::new(study_treatments()[0].clone(), proc());
        assert!(m.handle(0.0, Event::Tick).transition.is_none());
        assert!(m.handle(0.0, Event::Recorded).transition.is_none());
        m.handle(0.0, Event::Start);
        assert!(m
            .handle(0.0, Event::TareRead { mass_g: 1.0 })
            .transition
            .is_none());
        assert_eq!(m.state(), State::AwaitLoad);
    }
}
