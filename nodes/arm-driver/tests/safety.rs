//! Arm safety as a property: over random trajectories (good ones, and ones that break the
//! limits in every way a sender could) and random command sequences (replace, stop, emergency
//! stop, reset, gripper, steps of any length), no point the driver commands ever leaves the
//! joint position or velocity limits, and nothing moves after an emergency stop until reset.

use proptest::prelude::*;
use ugrasp_arm_driver::{Executor, ExecutorConfig, SimJaco, MAX_OPENING_M};
use ugrasp_msgs::{Duration, GripperCommand, Header, JointTrajectory, JointTrajectoryPoint, Time};
use ugrasp_robot::{IkConfig, Jaco, DOF, HOME};

/// A command to the driver.
#[derive(Debug, Clone)]
enum Command {
    /// A trajectory: each waypoint's step from the one before as a fraction of what each
    /// joint's velocity limit allows over the time between points (s), per-point velocities as
    /// fractions of the limits (up to 1.2: some refused, some just inside), a start delay (ms).
    Trajectory {
        steps: Vec<[f64; DOF]>,
        spacing_s: f64,
        velocities: Vec<[f64; DOF]>,
        delay_ms: u64,
    },
    Stop,
    EmergencyStop,
    Reset,
    Gripper(f64),
    /// Advance the clock this many ms and step.
    Step(u64),
}

fn joints(range: f64) -> impl Strategy<Value = [f64; DOF]> {
    proptest::array::uniform7(-range..range)
}

fn command() -> impl Strategy<Value = Command> {
    prop_oneof![
        3 => (
            proptest::collection::vec(joints(1.2), 1..5),
            0.02f64..2.0,
            proptest::collection::vec(joints(1.2), 0..5),
            0u64..300,
        )
            .prop_map(|(steps, spacing_s, velocities, delay_ms)| Command::Trajectory {
                steps,
                spacing_s,
                velocities,
                delay_ms
            }),
        1 => Just(Command::Stop),
        1 => Just(Command::EmergencyStop),
        1 => Just(Command::Reset),
        1 => (-0.05f64..0.2).prop_map(Command::Gripper),
        8 => (1u64..40).prop_map(Command::Step),
    ]
}

/// The trajectory message a command describes, starting at the arm's position `q` (its first
/// point there, so that it passes the start check and the rest of the checks are exercised).
fn message(arm: &Jaco, q: &[f64; DOF], c: &Command, now: Time) -> Option<JointTrajectory> {
    let Command::Trajectory { steps, spacing_s, velocities, delay_ms } = c else { return None };
    let limit: Vec<f64> = arm.limits().iter().map(|l| l.velocity).collect();
    let mut points = vec![JointTrajectoryPoint {
        positions: q.to_vec(),
        velocities: vec![0.0; DOF],
        accelerations: Vec::new(),
        effort: Vec::new(),
        time_from_start: Duration::default(),
    }];
    let mut at = q.to_vec();
    for (i, step) in steps.iter().enumerate() {
        let v = velocities.get(i).copied().unwrap_or([0.0; DOF]);
        for j in 0..DOF {
            at[j] += step[j] * limit[j] * spacing_s;
        }
        points.push(JointTrajectoryPoint {
            positions: at.clone(),
            velocities: (0..DOF).map(|j| v[j] * limit[j]).collect(),
            accelerations: Vec::new(),
            effort: Vec::new(),
            time_from_start: Duration::from_secs_f64(spacing_s * (i + 1) as f64),
        });
    }
    let start = Time::from_nanos(now.as_nanos() + delay_ms * 1_000_000);
    Some(JointTrajectory { header: Header::new(start, "j2s7s300_link_base"), joint_names: arm.joint_names(), points })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn no_commanded_point_leaves_the_limits_and_nothing_moves_after_an_emergency_stop(
        commands in proptest::collection::vec(command(), 1..60)
    ) {
        let arm = Jaco::new(IkConfig::default()).unwrap();
        let limits = arm.limits().to_vec();
        let config = ExecutorConfig { period_s: 0.01, watchdog_periods: 5.0, start_tolerance: 0.05 };
        let mut ex = Executor::new(Box::new(SimJaco::new(HOME, 0.1)), Jaco::new(IkConfig::default()).unwrap(), config);
        let mut now = Time::from_nanos(1_000_000_000);
        let mut step = ex.step(now);
        let mut frozen: Option<(Vec<f64>, f64)> = None;
        for c in &commands {
            match c {
                Command::Trajectory { .. } => {
                    let msg = message(&arm, &step.positions, c, now).unwrap();
                    let _ = ex.trajectory(&msg, now);
                }
                Command::Stop => { ex.stop(now); }
                Command::EmergencyStop => {
                    ex.emergency_stop(now);
                    frozen = Some((step.positions.to_vec(), step.joint_state.position[DOF]));
                }
                Command::Reset => { ex.reset(now); frozen = None; }
                Command::Gripper(p) => {
                    let refused = ex.gripper(GripperCommand { header: Header::new(now, ""), position: *p, max_effort: 10.0 }).is_err();
                    prop_assert_eq!(refused, frozen.is_some(), "a gripper command under emergency stop must be refused, and only then");
                }
                Command::Step(ms) => {
                    let before = step.positions;
                    let dt = *ms as f64 * 1e-3;
                    now = Time::from_nanos(now.as_nanos() + ms * 1_000_000);
                    step = ex.step(now);
                    let js = &step.joint_state;
                    for (j, l) in limits.iter().enumerate() {
                        let q = step.positions[j];
                        prop_assert!(l.contains(q), "{} at {q:.4} rad leaves its limits {:?}", l.name, l.position);
                        prop_assert!(js.velocity[j].abs() <= l.velocity * 1.05,
                            "{} commanded at {:.3} rad/s, limit {:.3}", l.name, js.velocity[j], l.velocity);
                        // Between steps too: the distance moved over the step's time.
                        if *ms <= 50 {
                            let moved = (q - before[j]).abs() / dt;
                            prop_assert!(moved <= l.velocity * 1.05 + 1e-9,
                                "{} moved at {moved:.3} rad/s over a step, limit {:.3}", l.name, l.velocity);
                        }
                    }
                    let opening = js.position[DOF];
                    prop_assert!((0.0..=MAX_OPENING_M).contains(&opening), "gripper at {opening}");
                    if let Some((q, g)) = &frozen {
                        prop_assert_eq!(&step.positions.to_vec(), q, "the arm moved after an emergency stop");
                        prop_assert!((opening - g).abs() < 1e-12, "the gripper moved after an emergency stop");
                    }
                }
            }
        }
    }
}
