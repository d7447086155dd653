//! Offline deterministic replay: a recording's inputs fed straight through a node's processing
//! in this process, in log-time order, with no Zenoh and no waiting; its outputs compared with
//! the outputs recorded in the file, every difference beyond a tolerance reported.
//!
//! Each recorded output is recomputed from the inputs it came from (found by stamp): the live
//! node skipped stale frames, so inputs without a recorded output are counted, not compared.

use std::collections::{BTreeMap, VecDeque};

use serde::Serialize;
use ugrasp_bus::Recording;
use ugrasp_interfaces::{
    CAMERA_INFO, COLOR_IMAGE, DEPTH_IMAGE, GRASP_CANDIDATES, JOINT_STATES, OBJECT_MASK, PLAN_STATUS,
};
use ugrasp_msgs::{decode, GraspCandidate, GraspCandidates, Message, PlanStatus};

/// The nodes whose processing can be replayed offline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum OfflineNode {
    /// Color + depth + camera info → grasp candidates.
    Perception,
    /// Grasp candidates + joint states + camera info → plan status.
    Planner,
}

/// Largest differences that still count as equal.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Tolerance {
    /// Pixels (u, v, width).
    pub px: f32,
    /// Angles (rad).
    pub rad: f32,
    /// Quality, metres and seconds.
    pub value: f32,
}

impl Default for Tolerance {
    fn default() -> Self {
        Self { px: 0.5, rad: 1e-3, value: 1e-4 }
    }
}

/// What an offline replay found.
#[derive(Debug, Clone, Serialize)]
pub struct OfflineReport {
    /// The node replayed.
    pub node: OfflineNode,
    /// The parameters it ran with.
    pub params: Vec<String>,
    /// Input messages read.
    pub inputs: u64,
    /// Outputs recorded in the file.
    pub recorded_outputs: u64,
    /// Outputs recomputed and compared.
    pub compared: u64,
    /// Compared outputs that differ.
    pub differing_outputs: u64,
    /// Recorded outputs whose inputs are not in the file.
    pub missing_inputs: u64,
    /// Input frames the live node produced no output for (it skipped them as stale).
    pub skipped_live: u64,
    /// Every difference, one line each.
    pub differences: Vec<String>,
    /// Why reading stopped early, if it did.
    pub damage: Option<String>,
    /// The tolerance used.
    pub tolerance: Tolerance,
}

impl OfflineReport {
    fn new(node: OfflineNode, params: &[String]) -> Self {
        Self {
            node,
            params: params.to_vec(),
            inputs: 0,
            recorded_outputs: 0,
            compared: 0,
            differing_outputs: 0,
            missing_inputs: 0,
            skipped_live: 0,
            differences: Vec::new(),
            damage: None,
            tolerance: Tolerance::default(),
        }
    }

    /// The report for people.
    pub fn lines(&self) -> Vec<String> {
        let mut lines = vec![format!(
            "offline {:?}: {} inputs, {} recorded outputs, {} compared, {} differ, {} without their inputs in the file, {} input frames skipped live",
            self.node, self.inputs, self.recorded_outputs, self.compared, self.differing_outputs, self.missing_inputs, self.skipped_live
        )];
        lines.extend(self.differences.iter().take(50).map(|d| format!("  {d}")));
        if self.differences.len() > 50 {
            lines.push(format!("  … and {} more", self.differences.len() - 50));
        }
        if let Some(d) = &self.damage {
            lines.push(format!("warning: {d}"));
        }
        lines.push(if self.differences.is_empty() && self.compared > 0 {
            "the outputs match the recording".into()
        } else if self.compared == 0 {
            "nothing was compared: the recording holds no outputs of this node with their inputs".into()
        } else {
            "the outputs DIFFER from the recording".into()
        });
        lines
    }

    fn differ(&mut self, what: String) {
        self.differences.push(what);
    }
}

/// Recent messages by stamp, bounded so a long recording does not fill memory.
struct ByStamp<T> {
    items: VecDeque<(u64, T)>,
    cap: usize,
}

impl<T> ByStamp<T> {
    fn new(cap: usize) -> Self {
        Self { items: VecDeque::new(), cap }
    }
    fn push(&mut self, stamp: u64, item: T) {
        if self.items.len() == self.cap {
            self.items.pop_front();
        }
        self.items.push_back((stamp, item));
    }
    /// The item nearest `stamp` within `tolerance_ns`, taken out.
    fn take_near(&mut self, stamp: u64, tolerance_ns: u64) -> Option<T> {
        let (i, _) = self
            .items
            .iter()
            .enumerate()
            .map(|(i, (s, _))| (i, s.abs_diff(stamp)))
            .filter(|(_, d)| *d <= tolerance_ns)
            .min_by_key(|(_, d)| *d)?;
        self.items.remove(i).map(|(_, t)| t)
    }
}

fn decoded<M: Message>(path: &str, data: &[u8]) -> Result<M, String> {
    decode::<M>(data).map_err(|e| format!("'{path}': not a {}: {e}", M::DEFINITION.name))
}

/// Feeds each message of `recording` (its key's path and its CDR bytes) to `handle`: what
/// `handle` cannot use becomes a listed difference, and damage that ended the reading is noted.
fn each_message(
    recording: &Recording,
    report: &mut OfflineReport,
    mut handle: impl FnMut(&mut OfflineReport, &str, &[u8]) -> Result<(), String>,
) -> anyhow::Result<()> {
    let mut messages = recording.messages()?;
    for m in messages.by_ref() {
        if let Err(reason) = handle(report, m.path(), &m.data) {
            report.differ(reason);
        }
    }
    report.damage = messages.damage().map(str::to_owned);
    Ok(())
}

/// Replays `recording` through `node` with these parameters (as `ugrasp node` takes them).
pub fn replay_offline(recording: &Recording, node: OfflineNode, params: &[String]) -> anyhow::Result<OfflineReport> {
    match node {
        OfflineNode::Perception => perception(recording, params),
        OfflineNode::Planner => planner(recording, params),
    }
}

fn perception(recording: &Recording, param_pairs: &[String]) -> anyhow::Result<OfflineReport> {
    use ugrasp_bus::NodeParams;
    use ugrasp_perception::{Input, Next, Pair, Pairing};
    let params: ugrasp_perception::Params = ugrasp_bus::parse_params(param_pairs)?;
    params.validate()?;
    let source = params.source()?;
    let mut report = OfflineReport::new(OfflineNode::Perception, param_pairs);
    // The live node's own core pairs the frames, in log-time order; each pair it forms waits
    // here, by its color stamp, for the output the live node recorded for it.
    let mut pairing = Pairing::<()>::new(params.pair_tolerance_s, source.needs_mask());
    let mut pairs = ByStamp::<Pair<()>>::new(64);
    let mut formed = 0u64;
    each_message(recording, &mut report, |report, path, data| {
        let input = if path == COLOR_IMAGE.path {
            Input::Color(decoded(path, data)?, ())
        } else if path == DEPTH_IMAGE.path {
            Input::Depth(decoded(path, data)?, ())
        } else if path == CAMERA_INFO.path {
            Input::Info(decoded(path, data)?)
        } else if path == OBJECT_MASK.path && source.needs_mask() {
            Input::Mask(decoded(path, data)?)
        } else if path == GRASP_CANDIDATES.path {
            let recorded: GraspCandidates = decoded(path, data)?;
            report.recorded_outputs += 1;
            let Some(pair) = pairs.take_near(recorded.header.stamp.as_nanos(), 0) else {
                report.missing_inputs += 1;
                return Ok(());
            };
            report.compared += 1;
            let at = format!("frame {:.3}", recorded.header.stamp.as_secs_f64());
            match source.process(&pair) {
                Ok(found) => {
                    let before = report.differences.len();
                    if recorded.model != source.model() {
                        report.differ(format!("{at}: model '{}' recorded, '{}' now", recorded.model, source.model()));
                    }
                    compare_candidates(report, &at, &recorded.candidates, &found.candidates);
                    if report.differences.len() > before {
                        report.differing_outputs += 1;
                    }
                }
                Err(reason) => {
                    report.differing_outputs += 1;
                    report.differ(format!(
                        "{at}: recorded {} candidates, now refused: {reason}",
                        recorded.candidates.len()
                    ));
                }
            }
            return Ok(());
        } else {
            return Ok(());
        };
        report.inputs += 1;
        pairing.push(input);
        // Each input forms at most one pair; refusals have no recorded output to compare.
        if let Next::Ready(pair) = pairing.take_pair() {
            formed += 1;
            pairs.push(pair.color.header.stamp.as_nanos(), pair);
        }
        Ok(())
    })?;
    report.skipped_live = formed.saturating_sub(report.compared);
    Ok(report)
}

fn compare_candidates(report: &mut OfflineReport, at: &str, recorded: &[GraspCandidate], ours: &[GraspCandidate]) {
    let tol = report.tolerance;
    if recorded.len() != ours.len() {
        report.differ(format!("{at}: {} candidates recorded, {} now", recorded.len(), ours.len()));
    }
    for (rank, (a, b)) in recorded.iter().zip(ours).enumerate() {
        let mut fields = Vec::new();
        let angle_gap = {
            let d = (a.angle - b.angle).rem_euclid(std::f32::consts::PI);
            d.min(std::f32::consts::PI - d)
        };
        let checks = [
            ("u", a.u, b.u, (a.u - b.u).abs() > tol.px),
            ("v", a.v, b.v, (a.v - b.v).abs() > tol.px),
            ("angle", a.angle, b.angle, angle_gap > tol.rad),
            ("width_px", a.width_px, b.width_px, (a.width_px - b.width_px).abs() > tol.px),
            ("width_m", a.width_m, b.width_m, (a.width_m - b.width_m).abs() > tol.value),
            ("quality", a.quality, b.quality, (a.quality - b.quality).abs() > tol.value),
            ("depth_m", a.depth_m, b.depth_m, (a.depth_m - b.depth_m).abs() > tol.value),
        ];
        for (name, was, now, differs) in checks {
            if differs {
                fields.push(format!("{name} {was} → {now}"));
            }
        }
        if a.depth_estimated != b.depth_estimated {
            fields.push(format!("depth_estimated {} → {}", a.depth_estimated, b.depth_estimated));
        }
        if !fields.is_empty() {
            report.differ(format!("{at}: candidate #{rank}: {}", fields.join(", ")));
        }
    }
}

fn planner(recording: &Recording, param_pairs: &[String]) -> anyhow::Result<OfflineReport> {
    use ugrasp_bus::NodeParams;
    let params: ugrasp_planner::Params = ugrasp_bus::parse_params(param_pairs)?;
    params.validate()?;
    anyhow::ensure!(
        params.orientation == ugrasp_robot::Orientation::Viewpoint,
        "offline planner replay needs orientation=viewpoint: surface normals come from a live query to normal-est"
    );
    let planner = ugrasp_planner::planner(&params)?;
    let shipped = ugrasp_robot::Camera::shipped()?;
    let mut report = OfflineReport::new(OfflineNode::Planner, param_pairs);
    let mut inputs =
        ugrasp_planner::PlanInputs::new((shipped.min_depth_m, shipped.max_depth_m), params.joint_state_tolerance_s);
    // Candidates by stamp, with the arm and camera as the live planner saw them on arrival
    // (or why it could not plan on them).
    let mut pending: BTreeMap<u64, (GraspCandidates, Result<ugrasp_planner::FrameInputs, String>)> = BTreeMap::new();
    let mut candidate_sets = 0u64;
    each_message(recording, &mut report, |report, path, data| {
        if path == JOINT_STATES.path {
            report.inputs += 1;
            inputs.joint_state(&planner.arm, &decoded(path, data)?)?;
        } else if path == CAMERA_INFO.path {
            report.inputs += 1;
            inputs.camera_info(decoded(path, data)?);
        } else if path == GRASP_CANDIDATES.path {
            report.inputs += 1;
            candidate_sets += 1;
            let c: GraspCandidates = decoded(path, data)?;
            if pending.len() >= 256 {
                pending.pop_first();
            }
            let frame = inputs.for_frame(&c);
            pending.insert(c.header.stamp.as_nanos(), (c, frame));
        } else if path == PLAN_STATUS.path {
            let recorded: PlanStatus = decoded(path, data)?;
            report.recorded_outputs += 1;
            let stamp = recorded.header.stamp;
            let Some((candidates, Ok(frame))) = pending.remove(&stamp.as_nanos()) else {
                report.missing_inputs += 1;
                return Ok(());
            };
            report.compared += 1;
            let outcome = planner.plan(&frame.request(&candidates, None));
            let ours = outcome.status;
            let at = format!("frame {:.3}", stamp.as_secs_f64());
            let mut fields = Vec::new();
            if recorded.success != ours.success || recorded.chosen != ours.chosen {
                fields.push(format!(
                    "chose #{} (success {}) → #{} (success {})",
                    recorded.chosen, recorded.success, ours.chosen, ours.success
                ));
            }
            let gap = (recorded.plan_duration.as_secs_f64() - ours.plan_duration.as_secs_f64()).abs();
            if gap > f64::from(report.tolerance.value) {
                fields.push(format!(
                    "plan duration {:.4} s → {:.4} s",
                    recorded.plan_duration.as_secs_f64(),
                    ours.plan_duration.as_secs_f64()
                ));
            }
            if recorded.rejections != ours.rejections {
                fields.push(format!("rejections {:?} → {:?}", recorded.rejections, ours.rejections));
            }
            if !fields.is_empty() {
                report.differing_outputs += 1;
                report.differ(format!("{at}: {}", fields.join("; ")));
            }
        }
        Ok(())
    })?;
    report.skipped_live = candidate_sets.saturating_sub(report.compared + report.missing_inputs);
    Ok(report)
}
