//! A launched graph with the grasp loop beside it: `ugrasp launch --attempts` and each run of
//! `ugrasp eval` start the nodes, join them on a session of their own, wait for every node,
//! run the cycles on the graph's clock, then stop the graph.

use std::time::Duration;

use ugrasp_bus::{Namespace, Shutdown};
use ugrasp_grasp_loop::{run_cycles, CycleConfig, CycleReport};

use crate::file::NodeSpec;
use crate::kinds::NodeKind;
use crate::runner::{run_graph, NodeOutcome};

/// The identity the grasp loop presents in a secured graph (it moves the arm to the
/// observation pose and resets the world between attempts).
pub const SUPERVISOR_IDENTITY: &str = "supervisor";

/// Runs `nodes` and `config`'s cycles on them; stops the graph when the cycles are done or on
/// `shutdown`. The reports are `None` when the graph ended first. `wait_for` bounds the wait
/// for every node's liveliness; `on_report` sees each cycle's report as it comes.
pub async fn run_graph_with_cycles(
    mut nodes: Vec<NodeSpec>,
    namespace: &Namespace,
    config: &CycleConfig,
    shutdown: &Shutdown,
    wait_for: Duration,
    on_report: &mut dyn FnMut(&CycleReport),
) -> anyhow::Result<(Vec<NodeOutcome>, Option<Vec<CycleReport>>)> {
    wait_for_the_loop(&mut nodes);
    // Join the graph the way its nodes do.
    let client = nodes
        .iter()
        .find(|n| n.kind != NodeKind::Router)
        .ok_or_else(|| anyhow::anyhow!("the grasp loop needs nodes besides the router"))?;
    let names: Vec<String> = nodes.iter().filter(|n| n.kind != NodeKind::Router).map(|n| n.name.clone()).collect();
    let sim_time = nodes.iter().any(|n| n.sim_time);
    let args = ugrasp_bus::BusArgs {
        config: client.zenoh.config.clone(),
        connect: client.zenoh.connect.clone(),
        keystore: client.zenoh.keystore.clone(),
        identity: Some(SUPERVISOR_IDENTITY.to_owned()),
        ..ugrasp_bus::BusArgs::in_namespace(namespace)
    };
    let (graph_trigger, graph_stop) = Shutdown::manual();
    let mut graph = tokio::spawn(run_graph(nodes, namespace.clone(), graph_stop));
    let session = ugrasp_bus::open_session(&args, ugrasp_bus::Role::Node).await?;
    let bus = ugrasp_bus::Bus::new(session, namespace.clone());
    // The cycles read the graph's clock: simulated time when its nodes do.
    let clock = if sim_time {
        let (clock, setter) = ugrasp_bus::Clock::simulated(ugrasp_msgs::Time::default());
        ugrasp_bus::follow_clock(&bus, std::sync::Arc::new(setter)).await?;
        clock
    } else {
        ugrasp_bus::Clock::wall()
    };
    let cycles = async {
        wait_for_nodes(&bus, &names, wait_for).await?;
        tracing::info!("all {} nodes up; running {} grasp cycles", names.len(), config.attempts);
        run_cycles(&bus, &clock, config, shutdown, on_report).await
    };
    let (reports, outcomes) = tokio::select! {
        reports = cycles => {
            graph_trigger.fire();
            (Some(reports), graph.await?)
        }
        outcomes = &mut graph => (None, outcomes?),
    };
    let _ = bus.session().close().await;
    Ok((outcomes, reports.transpose()?))
}

/// Makes each world on simulated time wait for the loop's outcome subscriber too (the last it
/// makes) before time starts: otherwise a fast perception can plan, and the arm execute, the
/// first scene's grasp before the loop listens, and the loop's first attempt is the second
/// scene. A `wait_for` that is not a list is left for the world to refuse.
fn wait_for_the_loop(nodes: &mut [NodeSpec]) {
    let outcome = toml::Value::from(ugrasp_interfaces::GRASP_OUTCOME.path);
    for node in nodes.iter_mut().filter(|n| n.kind == NodeKind::SimWorld && n.sim_time) {
        let mut topics = match node.params.get("wait_for") {
            None => ugrasp_sim_world::Params::default().wait_for.into_iter().map(toml::Value::from).collect(),
            Some(toml::Value::Array(topics)) => topics.clone(),
            Some(_) => continue,
        };
        if !topics.contains(&outcome) {
            topics.push(outcome.clone());
        }
        node.params.insert("wait_for".into(), toml::Value::Array(topics));
    }
}

/// Waits until every named node's liveliness token is up.
pub async fn wait_for_nodes(bus: &ugrasp_bus::Bus, names: &[String], timeout: Duration) -> anyhow::Result<()> {
    let deadline = std::time::Instant::now() + timeout;
    loop {
        let up = ugrasp_bus::live_nodes(bus.session(), bus.namespace(), Duration::from_millis(500)).await?;
        let missing: Vec<&str> = names.iter().filter(|n| !up.contains(n)).map(String::as_str).collect();
        if missing.is_empty() {
            return Ok(());
        }
        anyhow::ensure!(
            std::time::Instant::now() < deadline,
            "nodes not up within {timeout:?}: {}",
            missing.join(", ")
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn worlds_on_simulated_time_wait_for_the_loops_outcome_subscriber() {
        let world = |params: &str, sim_time: bool| {
            NodeSpec::on_loopback("world", NodeKind::SimWorld, params.parse().unwrap(), 7447, sim_time)
        };
        let mut nodes = vec![
            world("", true),
            world("wait_for = [\"clock\"]", true),
            world("wait_for = [\"clock\", \"world/grasp_outcome\"]", true),
            world("wait_for = \"clock\"", true),
            world("", false),
            NodeSpec::on_loopback("planner", NodeKind::Planner, toml::Table::new(), 7447, true),
        ];
        wait_for_the_loop(&mut nodes);
        let topics = |i: usize| nodes[i].params.get("wait_for").map(|v| v.to_string());
        assert_eq!(topics(0).unwrap(), r#"["camera/color/image_raw", "clock", "world/grasp_outcome"]"#);
        assert_eq!(topics(1).unwrap(), r#"["clock", "world/grasp_outcome"]"#);
        assert_eq!(topics(2).unwrap(), r#"["clock", "world/grasp_outcome"]"#);
        assert_eq!(topics(3).unwrap(), r#""clock""#, "not a list: the world refuses it");
        assert_eq!((topics(4), topics(5)), (None, None), "a wall-clock world and other nodes are left as they are");
    }
}
