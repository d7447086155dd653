//! The planner's logic, apart from the bus: candidates and joint states in, a plan and its
//! status out.

use std::collections::VecDeque;
use std::time::Instant;

use ugrasp_msgs::{
    CameraInfo, Duration, GraspCandidate, GraspCandidates, GripperCommand, Header, JointState, JointTrajectory,
    PlanStatus, Time,
};
use ugrasp_robot::nalgebra::{Isometry3, UnitQuaternion};
use ugrasp_robot::{
    align_with_normal, grasp_in_base, grasp_in_camera, plan_grasp, to_joint_trajectory, Camera, GraspPlan, ImageGrasp,
    Jaco, Orientation, PlanConfig,
};

/// Joint states of the last seconds, to find the arm's pose when a frame was taken.
#[derive(Debug)]
pub struct JointHistory {
    states: VecDeque<(Time, Vec<f64>)>,
    span_s: f64,
}

impl JointHistory {
    /// A history keeping `span_s` seconds.
    pub fn new(span_s: f64) -> Self {
        Self { states: VecDeque::new(), span_s }
    }

    /// Adds a state, in the arm's joint order; an error names a missing joint.
    pub fn push(&mut self, arm: &Jaco, state: &JointState) -> Result<(), String> {
        let q = arm.positions_of(state)?;
        let t = state.header.stamp;
        while self.states.front().is_some_and(|(old, _)| t.as_secs_f64() - old.as_secs_f64() > self.span_s) {
            self.states.pop_front();
        }
        self.states.push_back((t, q));
        Ok(())
    }

    /// The newest state.
    pub fn latest(&self) -> Option<&[f64]> {
        self.states.back().map(|(_, q)| q.as_slice())
    }

    /// The state nearest in time to `stamp`, if one lies within `tolerance_s`.
    pub fn at(&self, stamp: Time, tolerance_s: f64) -> Option<&[f64]> {
        let t = stamp.as_secs_f64();
        self.states
            .iter()
            .map(|(s, q)| ((s.as_secs_f64() - t).abs(), q))
            .filter(|(d, _)| *d <= tolerance_s)
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, q)| q.as_slice())
    }
}

/// A camera model from a CameraInfo message (depth range of the shipped camera).
pub fn camera_from_info(info: &CameraInfo, range: (f64, f64)) -> Result<Camera, String> {
    let (fx, fy, cx, cy) = info.intrinsics();
    if !(fx > 0.0 && fy > 0.0) {
        return Err(format!("camera info has no focal length (fx {fx}, fy {fy})"));
    }
    Ok(Camera { width: info.width, height: info.height, fx, fy, cx, cy, min_depth_m: range.0, max_depth_m: range.1 })
}

/// What the planner knows when candidates arrive: the arm's recent joint states and the newest
/// camera calibration. The live node and offline replay feed it the same way.
#[derive(Debug)]
pub struct PlanInputs {
    history: JointHistory,
    info: Option<CameraInfo>,
    depth_range: (f64, f64),
    joint_state_tolerance_s: f64,
}

/// The arm and camera as they were for one frame: what [`PlanRequest`] borrows.
#[derive(Debug, Clone)]
pub struct FrameInputs {
    /// The camera of the frame's calibration.
    pub camera: Camera,
    /// The arm's joints when the frame was taken.
    pub q_at_frame: Vec<f64>,
    /// The arm's newest joints (where the trajectory starts).
    pub q_now: Vec<f64>,
}

impl FrameInputs {
    /// The planning request of these inputs for `candidates`.
    pub fn request<'a>(
        &'a self,
        candidates: &'a GraspCandidates,
        normals: Option<&'a [Result<UnitQuaternion<f64>, String>]>,
    ) -> PlanRequest<'a> {
        PlanRequest { candidates, camera: &self.camera, q_at_frame: &self.q_at_frame, q_now: &self.q_now, normals }
    }
}

impl PlanInputs {
    /// Inputs with the camera's depth range and the largest gap between a frame and its joint
    /// state (s); ten seconds of joint states cover a frame's trip through a slow perception.
    pub fn new(depth_range: (f64, f64), joint_state_tolerance_s: f64) -> Self {
        Self { history: JointHistory::new(10.0), info: None, depth_range, joint_state_tolerance_s }
    }

    /// A joint state; an error names a missing joint.
    pub fn joint_state(&mut self, arm: &Jaco, state: &JointState) -> Result<(), String> {
        self.history.push(arm, state)
    }

    /// A camera calibration.
    pub fn camera_info(&mut self, info: CameraInfo) {
        self.info = Some(info);
    }

    /// The arm and camera for the frame of `candidates`; an error says what is missing.
    pub fn for_frame(&self, candidates: &GraspCandidates) -> Result<FrameInputs, String> {
        let info = self.info.as_ref().ok_or("no camera info yet")?;
        let camera = camera_from_info(info, self.depth_range)?;
        let q_now = self.history.latest().ok_or("no joint state yet")?.to_vec();
        let q_at_frame = self
            .history
            .at(candidates.header.stamp, self.joint_state_tolerance_s)
            .ok_or_else(|| format!("no joint state within {} s of the frame's stamp", self.joint_state_tolerance_s))?
            .to_vec();
        Ok(FrameInputs { camera, q_at_frame, q_now })
    }
}

/// Everything one planning round needs.
#[derive(Debug)]
pub struct PlanRequest<'a> {
    /// The candidates, best first.
    pub candidates: &'a GraspCandidates,
    /// The camera of their frame.
    pub camera: &'a Camera,
    /// Arm joints when the frame was taken.
    pub q_at_frame: &'a [f64],
    /// Arm joints now: the plan starts here.
    pub q_now: &'a [f64],
    /// Per candidate, the approach rotation onto its surface normal (surface-normal
    /// orientation only), or why there is none.
    pub normals: Option<&'a [Result<UnitQuaternion<f64>, String>]>,
}

/// A plan ready to publish, or none, with the status that explains it.
#[derive(Debug)]
pub struct PlanOutcome {
    /// The chosen candidate's plan.
    pub plan: Option<GraspPlan>,
    /// Status for the bus.
    pub status: PlanStatus,
}

/// Turns ranked candidates into the plan of the first reachable one.
#[derive(Debug)]
pub struct Planner {
    /// The arm.
    pub arm: Jaco,
    /// ee_T_camera.
    pub ee_t_camera: Isometry3<f64>,
    /// How grasps are planned.
    pub config: PlanConfig,
    /// How grasps are oriented.
    pub orientation: Orientation,
    /// Candidates tried at most.
    pub max_candidates: usize,
}

impl Planner {
    /// Tries the candidates in rank order until one can be planned.
    pub fn plan(&self, request: &PlanRequest<'_>) -> PlanOutcome {
        let started = Instant::now();
        let mut rejections = Vec::new();
        let mut chosen = None;
        let base_t_ee = self.arm.forward(request.q_at_frame);
        for (rank, candidate) in request.candidates.candidates.iter().enumerate().take(self.max_candidates) {
            let result = base_t_ee
                .as_ref()
                .map_err(|e| format!("arm pose at the frame: {e}"))
                .and_then(|base_t_ee| self.plan_one(rank, candidate, base_t_ee, request));
            match result {
                Ok(plan) => {
                    chosen = Some((rank, plan));
                    break;
                }
                Err(reason) => {
                    rejections.push(format!("#{rank} at ({:.0}, {:.0}): {reason}", candidate.u, candidate.v))
                }
            }
        }
        if request.candidates.candidates.is_empty() {
            rejections.push("no candidates in this frame".into());
        }
        let status = PlanStatus {
            header: request.candidates.header.clone(),
            success: chosen.is_some(),
            chosen: chosen.as_ref().map_or(-1, |(rank, _)| *rank as i32),
            rejections,
            plan_duration: Duration::from_secs_f64(chosen.as_ref().map_or(0.0, |(_, p)| p.duration())),
            planning_time: Duration::from_std(started.elapsed()),
        };
        PlanOutcome { plan: chosen.map(|(_, p)| p), status }
    }

    fn plan_one(
        &self,
        rank: usize,
        candidate: &GraspCandidate,
        base_t_ee: &Isometry3<f64>,
        request: &PlanRequest<'_>,
    ) -> Result<GraspPlan, String> {
        let camera = request.camera;
        let depth = f64::from(candidate.depth_m);
        if !(depth >= camera.min_depth_m && depth <= camera.max_depth_m) {
            return Err(format!(
                "depth {depth:.3} m outside the camera's {}–{} m",
                camera.min_depth_m, camera.max_depth_m
            ));
        }
        let grasp = ImageGrasp {
            u: f64::from(candidate.u),
            v: f64::from(candidate.v),
            depth_m: depth,
            angle: f64::from(candidate.angle),
            width_m: f64::from(candidate.width_m),
        };
        let mut in_camera = grasp_in_camera(camera, &grasp).map_err(|e| e.to_string())?;
        if self.orientation == Orientation::SurfaceNormal {
            let normal = request.normals.and_then(|n| n.get(rank)).ok_or("no surface normal was looked up")?;
            let approach = normal.as_ref().map_err(|e| format!("surface normal: {e}"))?;
            in_camera = align_with_normal(&in_camera, approach);
        }
        let in_base = grasp_in_base(base_t_ee, &self.ee_t_camera, &in_camera);
        plan_grasp(&self.arm, request.q_now, &in_base, grasp.width_m, &self.config).map_err(|e| e.to_string())
    }

    /// The plan as a joint trajectory starting at `start` and its gripper commands.
    pub fn to_messages(&self, plan: &GraspPlan, start: Time) -> (JointTrajectory, Vec<GripperCommand>) {
        let header = Header::new(start, ugrasp_robot::BASE_LINK);
        let trajectory = to_joint_trajectory(header, self.arm.joint_names(), &plan.points);
        let start_ns = start.as_nanos();
        let gripper = plan
            .gripper
            .iter()
            .map(|g| GripperCommand {
                header: Header::new(Time::from_nanos(start_ns + (g.t * 1e9) as u64), ""),
                position: g.opening_m,
                max_effort: g.effort,
            })
            .collect();
        (trajectory, gripper)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ugrasp_robot::{IkConfig, HOME, JOINT_NAMES};

    fn state(at_ms: u64, q0: f64) -> JointState {
        let mut position = HOME.to_vec();
        position[0] = q0;
        JointState {
            header: Header { stamp: Time::from_nanos(at_ms * 1_000_000), frame_id: String::new() },
            name: JOINT_NAMES.iter().map(|n| n.to_string()).collect(),
            position,
            velocity: vec![0.0; JOINT_NAMES.len()],
            effort: Vec::new(),
        }
    }

    fn candidates(at_ms: u64) -> GraspCandidates {
        GraspCandidates {
            header: Header { stamp: Time::from_nanos(at_ms * 1_000_000), frame_id: "camera".into() },
            ..GraspCandidates::default()
        }
    }

    #[test]
    fn a_frame_takes_the_arm_pose_of_its_stamp_and_a_stale_joint_state_is_refused() {
        let arm = Jaco::new(IkConfig::default()).unwrap();
        let mut inputs = PlanInputs::new((0.1, 2.0), 0.05);
        let no_info = inputs.for_frame(&candidates(1000)).unwrap_err();
        assert!(no_info.contains("camera info"), "{no_info}");
        inputs.camera_info(CameraInfo {
            width: 640,
            height: 480,
            k: [600., 0., 320., 0., 600., 240., 0., 0., 1.],
            ..CameraInfo::default()
        });
        assert!(inputs.for_frame(&candidates(1000)).unwrap_err().contains("no joint state yet"));
        inputs.joint_state(&arm, &state(1000, 4.0)).unwrap();
        inputs.joint_state(&arm, &state(1100, 4.1)).unwrap();
        inputs.joint_state(&arm, &state(1200, 4.2)).unwrap();
        // The pose when the frame was taken, the newest pose to start from.
        let frame = inputs.for_frame(&candidates(1090)).unwrap();
        assert_eq!((frame.q_at_frame[0], frame.q_now[0]), (4.1, 4.2));
        // A frame older than every joint state within the tolerance: refused, with why.
        let stale = inputs.for_frame(&candidates(800)).unwrap_err();
        assert!(stale.contains("no joint state within 0.05 s"), "{stale}");
        // A state without the arm's joints is refused and changes nothing.
        let mut wrong = state(1300, 9.0);
        wrong.name[0] = "elbow".into();
        assert!(inputs.joint_state(&arm, &wrong).is_err());
        assert_eq!(inputs.for_frame(&candidates(1200)).unwrap().q_now[0], 4.2);
    }
}
