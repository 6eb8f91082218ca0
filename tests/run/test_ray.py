"""The Ray executor against a local Ray instance (skipped when ray is not installed)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from capbench.results import rundir
from capbench.run import runner
from capbench.run.config import parse_config
from capbench.run.episode import plan_episodes
from tests.run.fakes import BEHAVIOUR_VAR, FakeRunner, base_config, behaviour_env, fake_config

pytest.importorskip("ray", reason="ray is not installed (optional extra: pip install -e '.[ray]')")

HERE = Path(__file__).resolve().parent
# Every node and the driver bind to loopback: by default Ray binds to the machine's other
# interface (capbench honours RAY_NODE_IP_ADDRESS for the driver's node, and keeps Ray
# from turning a loopback address into the outward one: `ray_cluster.import_ray`).
LOOPBACK = "127.0.0.1"


@pytest.fixture(autouse=True)
def _loopback(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RAY_NODE_IP_ADDRESS", LOOPBACK)


@pytest.mark.slow
@pytest.mark.timeout(900)  # worker (or Ray) start-up on a loaded machine
def test_ray_streams_records_cancels_a_hung_task_and_survives_a_dead_worker(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Ray's workers inherit the environment of the local instance: let them import the fake.
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [
        str(HERE), os.environ.get("PYTHONPATH")])))
    monkeypatch.setenv("OPENAI_API_KEY", "sk-capbench-PLANTED-ray-0123456789")
    # One episode per host, so the crash (which takes its host's episodes with it) and the
    # hang land on different hosts.
    config = fake_config(tmp_path, executor="ray", workers=2, episode_time_limit_s=5.0)
    plan = plan_episodes(config)
    hung, crashed, probe = plan[0].id, plan[1].id, plan[2].id
    monkeypatch.setenv(BEHAVIOUR_VAR, behaviour_env({hung: "hang", crashed: "crash",
                                                     probe: "report_env"}))
    summary = runner.run(config, progress=False, factory=FakeRunner)
    by_id = {r.id: r for r in rundir.read_records(config.output_dir / rundir.EPISODES_FILE)[0]}
    assert len(by_id) == len(plan)
    assert by_id[hung].outcome == "timeout"
    assert by_id[crashed].outcome == "infra_error" and "ray task failed" in by_id[crashed].reason
    assert by_id[probe].reason == "[]"  # the episode hosts never see the provider's key
    assert all(r.outcome == "success" for i, r in by_id.items() if i not in {hung, crashed})
    assert all(r.worker.startswith("ray-") for r in by_id.values() if r.outcome == "success")
    assert summary.manifest.status == "complete"
    assert summary.manifest.versions["ray"]


@pytest.mark.slow
@pytest.mark.timeout(900)  # worker (or Ray) start-up on a loaded machine
def test_ray_with_the_gateway_actor_runs_episodes_like_the_local_pool(tmp_path: Path) -> None:
    """cot on the scripted stand-in: calls go to the gateway actor; outcomes match local."""
    outcomes = []
    for executor in ("ray", "local"):
        raw = base_config(tmp_path / executor, strategy={"name": "cot"},
                          llm={"backend": "scripted", "model": "scripted",
                               "cassette": str(tmp_path / f"{executor}.jsonl"),
                               "cassette_mode": "record"},
                          execution={"executor": executor, "workers": 2, "in_flight": 4})
        config = parse_config(raw)
        summary = runner.run(config, limit=4, progress=False)
        records = rundir.read_records(config.output_dir / rundir.EPISODES_FILE)[0]
        outcomes.append({r.id: (r.outcome, r.sim_steps, r.code) for r in records})
        assert all(r.usage.calls == 1 for r in records)
        assert len((tmp_path / f"{executor}.jsonl").read_text().splitlines()) == 4
        assert summary.manifest.status == "complete"
    assert outcomes[0] == outcomes[1] and len(outcomes[0]) == 4
    assert all(outcome == "success" for outcome, *_ in outcomes[0].values())



def test_a_loopback_node_address_keeps_ray_on_loopback(monkeypatch: pytest.MonkeyPatch) -> None:
    """Ray turns 127.0.0.1 (a cluster's address, the driver node's) into the machine's
    outward address; a driver then looks for a loopback cluster there and waits forever.
    With RAY_NODE_IP_ADDRESS on loopback, capbench's Ray keeps it. (On a machine with no
    outward interface both answers are loopback.)"""
    from ray._private import ray_constants, services

    from capbench.run.executors import ray_cluster

    monkeypatch.setattr(ray_constants, "ENABLE_RAY_CLUSTER", True)  # Ray's Linux default
    outward = services.resolve_ip_for_localhost(LOOPBACK)
    ray_cluster.import_ray()
    assert services.resolve_ip_for_localhost(LOOPBACK) == LOOPBACK
    assert services.canonicalize_bootstrap_address("127.0.0.1:6379") == "127.0.0.1:6379"
    monkeypatch.setenv("RAY_NODE_IP_ADDRESS", "10.1.2.3")  # a cluster's real address
    monkeypatch.setattr(ray_constants, "ENABLE_RAY_CLUSTER", True)
    ray_cluster.import_ray()
    assert services.resolve_ip_for_localhost(LOOPBACK) == outward


@pytest.mark.slow
@pytest.mark.timeout(900)  # two Ray nodes on a loaded machine
def test_ray_on_a_two_node_cluster_spreads_episodes_and_keeps_the_gateway_on_the_head(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A head and one worker node on this machine, both on 127.0.0.1 (one CPU each, so
    each node hosts one of the two episode hosts): cot episodes on the scripted stand-in
    land on both nodes, the gateway actor runs on the driver's node (the head), the run
    directory is the driver's, and the manifest holds each node's isolation layers."""
    from ray.cluster_utils import Cluster

    from capbench.run.executors import ray_cluster

    cluster = Cluster(initialize_head=True, head_node_args={
        "num_cpus": 1, "node_ip_address": LOOPBACK, "include_dashboard": False})
    try:
        cluster.add_node(num_cpus=1, node_ip_address=LOOPBACK)
        raw = base_config(tmp_path, strategy={"name": "cot"},
                          llm={"backend": "scripted", "model": "scripted"},
                          execution={"executor": "ray", "ray_address": cluster.address,
                                     "workers": 2, "in_flight": 2})
        config = parse_config(raw)
        made: list[ray_cluster.RayExecutor] = []
        real_build = runner.build_executor

        def build(*args: object, **kwargs: object) -> object:
            made.append(real_build(*args, **kwargs))  # type: ignore[arg-type]
            return made[-1]

        monkeypatch.setattr(runner, "build_executor", build)
        summary = runner.run(config, limit=6, progress=False)
        addresses = {node.node_ip_address for node in cluster.list_all_nodes()}
    finally:
        cluster.shutdown()
    assert addresses == {LOOPBACK}
    records = rundir.read_records(config.output_dir / rundir.EPISODES_FILE)[0]
    assert len(records) == 6 and all(r.outcome == "success" for r in records)
    nodes = {r.worker.split("-")[1] for r in records}  # ray-<node prefix>-<pid>
    assert len(nodes) == 2, [r.worker for r in records]
    executor = made[0]
    assert executor.head_node is not None and executor.gateway_node == executor.head_node
    manifest = rundir.read_manifest(config.output_dir)
    assert manifest is not None and manifest.node_isolation is not None
    assert executor.head_node in manifest.node_isolation
    assert {n[:8] for n in manifest.node_isolation} >= nodes
    assert all("seccomp" in layers for layers in manifest.node_isolation.values())
    assert summary.manifest.status == "complete"
