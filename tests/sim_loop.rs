//! The README's main command, shortened: `ugrasp launch FILE --attempts N` runs the simulated
//! grasp loop over Zenoh (world, arm driver, perception, normals, planner) and reports each
//! attempt and the success rate.

mod common;

use std::io::Read;
use std::time::Duration;

use common::*;
use ugrasp_bus::KeyLayout;

/// Starts `ugrasp launch FILE --attempts N --attempt-timeout T`; the launcher and a reader of
/// everything it prints.
fn start_attempts(
    file: &std::path::Path,
    attempts: u32,
    attempt_timeout_s: u32,
) -> (Proc, std::thread::JoinHandle<String>) {
    let mut cmd = ugrasp();
    cmd.arg("launch").arg(file).args(["--attempts", &attempts.to_string()]);
    cmd.args(["--attempt-timeout", &attempt_timeout_s.to_string()]);
    let mut launcher = spawn(cmd, "launch");
    // Read as it comes, so a full pipe never stalls the launcher.
    let mut stdout = launcher.child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut out = String::new();
        stdout.read_to_string(&mut out).unwrap();
        out
    });
    (launcher, reader)
}

/// `ugrasp launch FILE --attempts N`, its exit and everything it printed.
fn launch_attempts(file: &std::path::Path, attempts: u32, limit_s: u64) -> (std::process::ExitStatus, String) {
    let (mut launcher, reader) = start_attempts(file, attempts, 60);
    let exit = launcher.wait_timeout(Duration::from_secs(limit_s)).expect("the loop did not finish");
    (exit, reader.join().unwrap())
}

#[test]
fn a_short_closed_loop_of_grasp_attempts_completes() {
    let (port, ns) = (free_port(), unique_namespace("loop"));
    let dir = tempfile::tempdir().unwrap();
    // The shipped graph with a small network, so a test build keeps up.
    let file = TestGraph::new(&ns, port)
        .params("world", "rate_hz = 5.0, seed = 3")
        .params("arm", "start = \"observation\"")
        .params("perception", "weights = \"random\", input_size = 96, post = { threshold = 0.0 }")
        .params("planner", "plan = { speed_scale = 1.0 }")
        .write(dir.path());
    let (exit, out) = launch_attempts(&file, 2, 240);
    let tail: String =
        out.lines().filter(|l| l.starts_with("[attempts]") || l.contains("[world")).collect::<Vec<_>>().join("\n");
    assert!(exit.success(), "exit {exit}\n{tail}");
    for attempt in 1..=2 {
        let line = out
            .lines()
            .find(|l| l.starts_with(&format!("[attempts] attempt {attempt}/2: ")))
            .unwrap_or_else(|| panic!("no line for attempt {attempt}:\n{tail}"));
        // Every stage of the cycle was timed, or the line says why the attempt stopped short.
        assert!(line.contains("total "), "{line}");
        // The loop reports what the world judged: the same verdict, object and reason as the
        // world's own log line for that attempt, or (no attempt reached the world) why not.
        let (verdict, rest) = line.split_once(": ").unwrap().1.split_at(6);
        let judged = rest.trim_start().rsplit_once(" [").map_or(rest.trim_start(), |(j, _)| j);
        // Where the judge disagrees with physics the loop adds its verdict; the world logs its own.
        let judged = judged.split(" (the judge: ").next().unwrap_or(judged);
        if let Some(own) = judged.strip_prefix(':') {
            // No object: the loop's own failure (a timeout, no plan, the execution cut short).
            assert!(verdict == "FAILED" && !own.trim().is_empty(), "{line}");
        } else {
            let world = format!("attempt {}: {} {judged}", world_attempt(&out, judged), verdict.trim_end());
            assert!(out.contains(&world), "the world did not judge '{world}':\n{tail}");
        }
    }
    let rate = out.lines().find(|l| l.contains("success rate: ")).unwrap_or_else(|| panic!("no success rate:\n{tail}"));
    assert!(rate.contains("/2 ("), "{rate}");
    // The world judged real attempts and reset its scene after each.
    assert!(out.contains("INFO attempt 1: "), "{tail}");
    assert!(out.contains("scene 4: "), "no reset after the first attempt:\n{tail}");
    assert!(out.contains("[launch] summary:"), "{tail}");
}

/// One run of the evaluation's mode: simulated time as fast as the nodes allow, the world
/// holding time while the frame it showed is planned on, perception slowed by `latency_ms`.
/// Returns each attempt's line without its stage times (wall-clock parts), and the output.
/// `layout` is the graph's key layout; `world` adds to the world's parameters.
fn simulated_attempts(
    seed: u64,
    latency_ms: u64,
    attempts: u32,
    layout: KeyLayout,
    world: &str,
) -> (Vec<String>, String) {
    let (port, ns) = (free_port(), unique_namespace("simtime").with_layout(layout));
    let dir = tempfile::tempdir().unwrap();
    let file = TestGraph::new(&ns, port)
        .sim_time()
        .params(
            "world",
            &format!(
                "rate_hz = 5.0, seed = {seed}, hold_for_plan = true, real_time_factor = 0.0, threads = 1, \
                 wait_for = [\"camera/color/image_raw\", \"clock\", \"world/grasp_outcome\", \"perception/grasp_candidates\"]{world}"
            ),
        )
        .params("arm", "start = \"observation\"")
        .params(
            "perception",
            &format!("weights = \"random\", input_size = 96, post = {{ threshold = 0.0 }}, extra_latency_ms = {latency_ms}"),
        )
        .params("planner", "plan = { speed_scale = 1.0 }")
        .write(dir.path());
    let (exit, out) = launch_attempts(&file, attempts, 400);
    let tail: String =
        out.lines().filter(|l| l.starts_with("[attempts]") || l.contains("WARN")).collect::<Vec<_>>().join("\n");
    assert!(exit.success(), "exit {exit}\n{tail}");
    let lines: Vec<String> = (1..=attempts)
        .map(|a| {
            let line = out
                .lines()
                .find(|l| l.starts_with(&format!("[attempts] attempt {a}/{attempts}: ")))
                .unwrap_or_else(|| panic!("no line for attempt {a}:\n{tail}"));
            line.split(" [").next().unwrap().to_owned()
        })
        .collect();
    (lines, out)
}

/// Busy loops on every core until dropped.
struct BusyCores(Vec<std::process::Child>);

impl BusyCores {
    fn start() -> Self {
        let n = std::thread::available_parallelism().map_or(2, |n| n.get());
        Self(
            (0..n)
                .map(|_| std::process::Command::new("sh").args(["-c", "while :; do :; done"]).spawn().unwrap())
                .collect(),
        )
    }
}

impl Drop for BusyCores {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

#[test]
fn under_simulated_time_a_slow_perception_and_busy_cores_abort_nothing_and_a_seed_repeats_in_either_layout() {
    let busy = BusyCores::start();
    let (first, out) = simulated_attempts(3, 400, 2, KeyLayout::Ugrasp, "");
    let frames_shown = world_frames(&out);
    drop(busy);
    // No attempt ran into the watchdog, however slow perception and busy the machine.
    assert!(!out.contains("fell behind"), "the watchdog fired under simulated time:\n{out}");
    for line in &first {
        assert!(line.contains("HELD") || line.contains("FAILED"), "{line}");
        assert!(!line.contains("timed out"), "{line}");
    }
    // The same seed again, unloaded, without the delay and in ROS 2's key layout (rmw_zenoh's
    // keys, tokens and attachments): the same outcomes, object by object.
    let (second, out) = simulated_attempts(3, 0, 2, KeyLayout::Ros2 { domain_id: 4 }, "");
    assert_eq!(first, second, "two runs of seed 3 differ");
    assert!(!out.contains("attachment"), "a sample went without rmw_zenoh's attachment:\n{out}");
    // The evaluation's mode: frames only of the scenes to plan on. The same outcomes, with far
    // fewer frames rendered and perceived.
    let (third, out) = simulated_attempts(3, 0, 2, KeyLayout::Ugrasp, ", frames_while_moving = false");
    assert_eq!(first, third, "frames mid-motion changed an outcome");
    let frames = world_frames(&out);
    assert!(
        frames > 0 && 3 * frames < frames_shown,
        "{frames} frames without the motion's against {frames_shown} with it"
    );
}

/// The frames the world rendered, from its last log line.
fn world_frames(out: &str) -> u64 {
    let line = out
        .lines()
        .find(|l| l.contains("node down") && l.contains("node=world"))
        .unwrap_or_else(|| panic!("no `node down` line of the world in\n{out}"));
    let count = line.split("frames ").nth(1).and_then(|t| t.split(|c: char| !c.is_ascii_digit()).next());
    count.and_then(|n| n.parse().ok()).unwrap_or_else(|| panic!("no frame count in `{line}`"))
}

#[test]
fn the_closed_loop_evaluation_writes_its_report_and_every_trial() {
    let dir = tempfile::tempdir().unwrap();
    let out = ugrasp()
        .args([
            "eval",
            "--sets",
            "household",
            "--trials",
            "2",
            "--orientation",
            "viewpoint",
            "--generations",
            "4",
            "--model",
            concat!(env!("CARGO_MANIFEST_DIR"), "/../models/full.safetensors"),
            "--model",
            "oracle",
            "--out",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}\n{}", String::from_utf8_lossy(&out.stderr));
    let csv = std::fs::read_to_string(dir.path().join("trials.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 4, "{csv}");
    // The network's trials, then the oracle's on the same scenes (seeds 1000 and 1001).
    assert!(rows[..2].iter().all(|r| r.starts_with("full,viewpoint,household,")), "{csv}");
    assert!(rows[2..].iter().all(|r| r.starts_with("oracle,viewpoint,household,")), "{csv}");
    let seeds: Vec<&str> = rows.iter().map(|r| r.split(',').nth(3).unwrap()).collect();
    assert_eq!(seeds, ["1000", "1001", "1000", "1001"]);
    let held = rows[..2].iter().filter(|r| r.split(',').nth(6) == Some("true")).count();
    let report = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    let line = format!("| full | viewpoint | household | 2 | {} % ({held}/2) |", held * 50);
    assert!(report.contains(&line), "no `{line}` in\n{report}");
    assert!(report.contains("| UG-Net V3 best (published) | 95 ± 1 % | 97 ± 1 % |"), "{report}");
    assert!(report.contains("| full | household | 4 | "), "no RGG row in\n{report}");
    assert!(report.contains("| oracle | viewpoint | household | 2 | "), "no oracle row in\n{report}");
    // The pictures: success per object kind, and the network's Q map beside the image (Fig. 5).
    let chart = ugrasp_data::codec::read_rgb8(&dir.path().join("success.png")).unwrap();
    assert_eq!((chart.width, chart.height), (900, 420));
    let q = ugrasp_data::codec::read_rgb8(&dir.path().join("q-full-household.png")).unwrap();
    assert_eq!((q.width, q.height), (1280, 480));
    assert!(!dir.path().join("q-oracle-household.png").exists(), "the oracle has no Q map");
}

/// The number the world gave the attempt it judged with `judged` ("object: reason").
fn world_attempt(out: &str, judged: &str) -> u32 {
    out.lines()
        .filter_map(|l| l.split_once("INFO attempt ").map(|(_, r)| r))
        .find(|r| r.ends_with(judged))
        .and_then(|r| r.split_once(':')?.0.parse().ok())
        .unwrap_or_else(|| panic!("no world judgement ends with '{judged}'"))
}

/// Runs two cycles on simulated time with every node under a restart policy, kills `victims`
/// (node names) with SIGKILL as soon as the first grasp trajectory runs, and returns the
/// launcher's output once the loop is done, after checking what holds whoever was killed:
/// each victim was restarted, both cycles were reported, the second reached the world's judge.
async fn kill_mid_trajectory(test: &str, victims: &[&str]) -> String {
    let (port, ns) = (free_port(), unique_namespace(test));
    let dir = tempfile::tempdir().unwrap();
    let restart = r#"restart = { policy = "on-failure", max = 2, delay_s = 0.5 }"#;
    let file = TestGraph::new(&ns, port)
        .sim_time()
        .params(
            "world",
            // Time starts once the test watches (`test/watching`): its kill must land in the
            // first cycle's trajectory, however fast the graph came up.
            "rate_hz = 5.0, seed = 11, objects = [1, 1], kinds = [\"box\"], real_time_factor = 1.0, threads = 1, \
             wait_for = [\"camera/color/image_raw\", \"clock\", \"test/watching\"]",
        )
        .params("arm", "start = \"observation\"")
        .params("perception", "weights = \"oracle\"")
        .line("arm", restart)
        .line("perception", restart)
        .line("normals", restart)
        .line("planner", restart)
        .write(dir.path());
    let (mut launcher, reader) = start_attempts(&file, 2, 30);
    // Kill without warning as soon as the first grasp trajectory runs; the pids are asked first,
    // so that on a busy machine the kill still lands within that trajectory.
    let bus = test_bus(port, &ns).await;
    let executions =
        bus.subscriber(ugrasp_interfaces::EXECUTION_STATUS, ugrasp_bus::Buffering::Queue(64)).await.unwrap();
    let watching = bus.session().declare_subscriber(ns.key("test/watching")).await.unwrap();
    wait_for_nodes(&bus, victims, Duration::from_secs(120)).await;
    let mut pids = Vec::new();
    for victim in victims {
        pids.push(status(&bus, victim).await.pid);
    }
    let running = async {
        while let Some(e) = executions.recv().await {
            if e.msg.state == ugrasp_msgs::ExecutionStatus::EXECUTING {
                return;
            }
        }
    };
    tokio::time::timeout(Duration::from_secs(120), running).await.expect("no trajectory ran");
    drop(watching);
    for pid in pids {
        nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), nix::sys::signal::Signal::SIGKILL).unwrap();
    }
    bus.session().close().await.unwrap();

    let exit = launcher.wait_timeout(Duration::from_secs(300)).expect("the loop did not finish");
    let out = reader.join().unwrap();
    let tail: String = out
        .lines()
        .filter(|l| l.starts_with("[attempts]") || victims.iter().any(|v| l.starts_with(&format!("[{v}"))))
        .chain(out.lines().filter(|l| l.contains("[launch") || l.contains("restarts")))
        .collect::<Vec<_>>()
        .join("\n");
    for victim in victims {
        let restarted = out.lines().any(|l| l.starts_with(&format!("[{victim}")) && l.contains("restarting (1/2)"));
        assert!(restarted, "the launcher did not restart {victim}:\n{tail}");
        let summary = out.lines().any(|l| l.trim_start().starts_with(victim) && l.contains("restarts 1"));
        assert!(summary, "the summary does not count {victim}'s restart:\n{tail}");
    }
    // The second cycle got as far as executing a grasp (its verdict, held or not, is the
    // world's: with physics a grasp may close on nothing and name no object).
    let second = attempt_line(&out, 2, &tail);
    assert!(second.contains(" execute "), "the second cycle made no attempt: {second}\n{tail}");
    assert!(exit.success() || out.contains("restarts 1"), "exit {exit}:\n{tail}");
    out
}

/// The line of attempt `n` of 2.
fn attempt_line<'a>(out: &'a str, n: u32, tail: &str) -> &'a str {
    out.lines()
        .find(|l| l.starts_with(&format!("[attempts] attempt {n}/2: ")))
        .unwrap_or_else(|| panic!("no line for attempt {n}:\n{tail}"))
}

#[tokio::test(flavor = "multi_thread")]
async fn an_arm_killed_mid_trajectory_fails_its_cycle_with_why_restarts_and_the_next_cycle_runs() {
    let out = kill_mid_trajectory("kill-arm", &["arm"]).await;
    // The cycle the kill cut short is failed, with why: the loop's timeout on the execution, or
    // the world's judgement of the grasp the arm never finished.
    let first = attempt_line(&out, 1, "");
    let why = first.split_once("FAILED").map(|(_, why)| why.trim_start_matches([':', ' '])).unwrap_or_default();
    assert!(!why.is_empty() && !why.starts_with('['), "the cut cycle did not fail with a reason: {first}");
}

#[tokio::test(flavor = "multi_thread")]
async fn perception_and_the_planner_killed_mid_trajectory_are_restarted_and_the_next_cycle_runs() {
    // The running trajectory is the arm's own: the cut cycle may still hold; the next one needs
    // both back, and the restarted planner must not replace the running trajectory (it never
    // saw it start: its gate learns it from the arm's moving joints).
    kill_mid_trajectory("kill-perception-planner", &["perception", "planner"]).await;
}

#[test]
fn the_closed_loop_evaluation_refuses_an_unknown_set_before_any_trial() {
    let dir = tempfile::tempdir().unwrap();
    let out = ugrasp()
        .args(["eval", "--model", "oracle", "--sets", "household,kitchen", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "the trials ran on an unknown set: {text}");
    assert!(text.contains("--sets: unknown set `kitchen`; known: adversarial, household"), "{text}");
    assert!(!dir.path().join("trials.csv").exists(), "trials ran before the refusal");
}

#[test]
fn the_closed_loop_evaluation_refuses_a_filter_that_is_not_a_sigma_before_any_trial() {
    let dir = tempfile::tempdir().unwrap();
    let out =
        ugrasp().args(["eval", "--model", "oracle", "--q-sigma", "inf", "--out"]).arg(dir.path()).output().unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "the trials ran with an infinite σ: {text}");
    assert!(text.contains("--q-sigma: inf is not a σ"), "{text}");
    assert!(!dir.path().join("trials.csv").exists(), "trials ran before the refusal");
}
