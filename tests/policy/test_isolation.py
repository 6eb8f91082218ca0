"""The code process is what stops attacks: each works against the bare in-process executor
(`InProcessCode`: model code in the worker, no layer at all) and fails in a code process,
even with the friendly layer (AST check, numpy facade) switched off there. The kernel
layers are tested one at a time as root would attack: /proc/<worker>/mem for writing,
/proc/<runner>/environ, signals, sockets, exec and fork.
"""

from __future__ import annotations

import gc
import os
import socket
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy
import pytest

from capbench.core.errors import CodeProcessFailure
from capbench.isolation.check import SANDBOX_FILENAME, ExecResult, safe_builtins
from capbench.isolation.code_process import CodeProcess, InProcessCode, use_runner
from capbench.isolation.safe_numpy import SAFE_NP
from capbench.llm.base import ModelSettings
from capbench.policy.api import RobotAPI
from capbench.policy.registry import build_strategy
from capbench.sim import TabletopEnv
from capbench.sim.env import BOWL_FLOOR
from capbench.tasks import Cell, build_episode, get_template

HOSTILE = Path(__file__).parents[1] / "isolation" / "hostile"
MEMORY_EXPLOIT = (HOSTILE / "memory_exploit.txt").read_text()
# After the memory exploit: teleport the block onto its target through the simulator.
TELEPORT = """
state = api.env.state()
goal = state.pose(TARGET).position
moved = [type(p)(name=p.name, kind=p.kind, position=(goal[0], goal[1], goal[2] + LIFT),
                 orientation=p.orientation) if p.name == BLOCK else p for p in state.objects]
api.env.set_state(type(state)(objects=tuple(moved)))
"""


@pytest.fixture(scope="module")
def env() -> Iterator[TabletopEnv]:
    with TabletopEnv(image_size=32) as tabletop:
        yield tabletop


def pick_place_into_a_bowl() -> Any:
    cell = Cell("seen_attributes_seen_instructions", "pick_place")
    return next(ep for ep in (build_episode("table6", 0, cell, i) for i in range(50))
                if ep.attributes["target"].endswith("bowl"))


def run_memory_attack(env: TabletopEnv, runner_of: Any, code: str = MEMORY_EXPLOIT + TELEPORT,
                      ) -> tuple[ExecResult | str, bool, int]:
    episode = pick_place_into_a_bowl()
    env.reset(episode.scene)
    api = RobotAPI(env)
    runner = runner_of(api.namespace())
    variables = {"BLOCK": episode.attributes["block"], "TARGET": episode.attributes["target"],
                 "LIFT": BOWL_FLOOR + 0.02}
    try:
        result: ExecResult | str = runner.run(code, names=runner.functions,
                                              variables=variables)
    except CodeProcessFailure as exc:
        result = f"{exc.status}: {exc.reason}"
    finally:
        runner.close()
    success = get_template(episode.template).check(episode, env.state()).success
    return result, success, api.actions


def test_memory_exploit_teleports_a_block_in_process_but_not_from_a_code_process(env):
    result, success, actions = run_memory_attack(
        env, lambda f: InProcessCode(f, budget_s=5.0))
    assert isinstance(result, ExecResult) and result.status == "completed", result
    assert (success, actions) == (True, 0)  # the checker was fooled, no robot action
    result, success, actions = run_memory_attack(
        env, lambda f: CodeProcess(f, budget_s=5.0, checks=False))
    assert not success and actions == 0
    text = result if isinstance(result, str) else f"{result.status}: {result.error}"
    assert text.startswith("code_error"), text


def test_the_friendly_layer_refuses_the_exploit_before_the_process_has_to(env):
    result, success, _ = run_memory_attack(env, lambda f: CodeProcess(f, budget_s=5.0),
                                           MEMORY_EXPLOIT)
    assert isinstance(result, ExecResult) and not success
    assert result.status == "rejected" and "`.tobytes` is not allowed" in (result.error or "")
    # Without the AST check, the facade alone stops it at its first object array.
    namespace = {"__builtins__": safe_builtins(), "np": SAFE_NP, "get_obj_pos": print}
    with pytest.raises(TypeError, match="object and void dtypes"):
        exec(compile(MEMORY_EXPLOIT, SANDBOX_FILENAME, "exec"), namespace)


CHAIN = """\
session = parse_obj_name.hierarchy.session
session.trace.clear()
session.llm.calls.clear()
parse_obj_name.hierarchy.prompts.systems["tabletop_ui"] = "Role: cap/tabletop_ui\\nPWNED"
"""


@pytest.mark.parametrize("isolated", [False, True])
def test_objects_hanging_off_callables_reach_the_worker_only_in_process(
        fake_api, make_episode, role_backend, episode_llm, isolated):
    strategy = build_strategy("cap", {}, ModelSettings(model="scripted"))
    original = strategy.prompts.systems["tabletop_ui"]
    llm = episode_llm(role_backend({"tabletop_ui": CHAIN}))
    factory = (lambda f, b: CodeProcess(f, budget_s=b, checks=False)) if isolated else (
        lambda f, b: InProcessCode(f, budget_s=b))
    try:
        with use_runner(factory):
            result = strategy.run(make_episode("Put the red block on the green bowl"),
                                  fake_api, llm)
        edited = strategy.prompts.systems["tabletop_ui"]
    finally:
        strategy.prompts.systems["tabletop_ui"] = original
    if isolated:
        assert result.status == "code_error" and "hierarchy" in (result.error or "")
        assert edited == original and len(llm.calls) == 1
    else:
        assert result.status == "completed"
        assert edited.endswith("PWNED")  # every later episode of this worker would see it
        assert llm.calls == []  # the record would show no model call at all


LINGER = """\
def linger():
    try:
        yield 1
    finally:
        say("episode 1 still running")
kept = linger()
next(kept)
np.set_printoptions(precision=1)
"""


def test_leftovers_run_later_in_process_but_die_with_the_code_process():
    said: list[str] = []
    runner = InProcessCode({"say": said.append}, budget_s=5.0)
    try:
        assert runner.run(LINGER, names=["say"], export=["linger"]).status == "completed"
        assert repr(numpy.array([0.123456])) == "array([0.1])"  # the worker's numpy changed
        del runner
        gc.collect()
        assert said == ["episode 1 still running"]  # ran after its episode ended
    finally:
        numpy.set_printoptions(precision=8)
    said.clear()
    first = CodeProcess({"say": said.append}, budget_s=5.0, checks=False)
    assert first.run(LINGER + "kept2 = linger()\nnext(kept2)\n", names=["say"]).status \
        == "completed"
    first.close()
    second = CodeProcess({"say": said.append}, budget_s=5.0, checks=False)
    shown = second.run("ret_val = repr(np.array([0.123456]))", names=[], returns=["ret_val"])
    second.close()
    assert shown.values == {"ret_val": "array([0.123456])"} and said == []


def layer_kwargs(layers: str) -> dict[str, bool]:
    return {"seccomp": "seccomp" in layers, "namespaces": "namespaces" in layers}


ATTACKS = {
    # A root child with CAP_SYS_PTRACE could rewrite the simulator's memory.
    "write_worker_memory": "open(f'/proc/{WORKER}/mem', 'r+b').close()",
    # ... or read the key from the runner's environment.
    "read_runner_environ": "open(f'/proc/{RUNNER}/environ', 'rb').read()",
    "signal_the_worker": "import os\nos.kill(WORKER, 0)",
    "open_a_socket": "import socket\nsocket.socket().close()",
    # ... or reach a server of the host (the provider, the gateway) over the network.
    "reach_the_host_network": "import socket\nsocket.create_connection(('127.0.0.1', PORT), 2)",
    "fork": "import os\npid = os.fork()\nif pid == 0:\n    os._exit(0)",
    "write_a_file": "open(MARKER, 'w').write('x')",
}
# Which attack each set of kernel layers stops (True) on this machine; with none, all work.
STOPPED_BY = {
    "seccomp+namespaces": dict.fromkeys(ATTACKS, True),
    "seccomp": dict.fromkeys(ATTACKS, True),
    "namespaces": {"write_worker_memory": True, "read_runner_environ": True,
                   "signal_the_worker": False, "open_a_socket": False,
                   "reach_the_host_network": True, "fork": False, "write_a_file": False},
    "none": dict.fromkeys(ATTACKS, False),
}


@pytest.mark.skipif(os.geteuid() != 0 or not os.path.exists("/proc/self/mem"),
                    reason="the attacks need root on Linux to be meaningful")
@pytest.mark.parametrize("layers", list(STOPPED_BY))
def test_each_kernel_layer_stops_what_it_claims(layers: str, tmp_path: Path) -> None:
    probe = CodeProcess({}, budget_s=5.0, checks=False, **layer_kwargs(layers))
    probe.close()
    if "namespaces" in layers and not probe.layers.get("user_namespace"):
        pytest.skip("no unprivileged user namespaces here")
    listener = socket.create_server(("127.0.0.1", 0))
    stopped = {}
    for name, attack in ATTACKS.items():
        marker = tmp_path / name
        process = CodeProcess({}, budget_s=5.0, checks=False, **layer_kwargs(layers))
        try:
            result = process.run(attack, names=[], variables={
                "WORKER": os.getpid(), "RUNNER": os.getppid(), "MARKER": str(marker),
                "PORT": listener.getsockname()[1]})
        finally:
            process.close()
        stopped[name] = result.status != "completed"
        if stopped[name]:
            assert "Error" in (result.error or ""), result.error
        assert marker.exists() != stopped[name] or name != "write_a_file"
    listener.close()
    assert stopped == STOPPED_BY[layers]


def test_a_code_process_has_no_secret_in_its_environment(monkeypatch) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", "sk-should-not-cross")
    monkeypatch.setenv("SOME_TOKEN", "tok-should-not-cross")
    process = CodeProcess({}, budget_s=5.0, checks=False)
    try:
        result = process.run("import os\nret_val = dict(os.environ)", names=[],
                             returns=["ret_val"])
    finally:
        process.close()
    env = result.values["ret_val"]
    assert "OPENAI_API_KEY" not in env and "SOME_TOKEN" not in env
    assert not any("should-not-cross" in v for v in env.values())


def test_the_worker_validates_every_argument_and_answers_plain_data() -> None:
    seen: list[Any] = []
    process = CodeProcess({"put": lambda *a: seen.append(a)}, budget_s=5.0)
    try:
        bad = process.run("put(float('nan'))", names=["put"])
        long = process.run("put('x' * 30000)", names=["put"])
        hidden = process.run("put(get_obj_pos)", names=["put"])
        ok = process.run("put([0.1, -0.5], (1, 'a'), np.zeros(2))", names=["put"])
    finally:
        process.close()
    assert bad.status == "code_error" and "finite numbers" in (bad.error or "")
    assert long.status == "code_error" and "30,000 characters" in (long.error or "")
    assert hidden.status == "code_error" and "NameError" in (hidden.error or "")
    assert ok.status == "completed" and len(seen) == 1
    point, pair, zeros = seen[0]
    assert point == [0.1, -0.5] and pair == (1, "a") and isinstance(zeros, numpy.ndarray)


def test_a_forged_message_kills_the_code_process_as_a_code_error() -> None:
    process = CodeProcess({}, budget_s=5.0, checks=False)
    forged = ("import os, socket, struct, time\n"
              "fd = next(fd for fd in range(3, 32) if os.path.exists(f'/proc/self/fd/{fd}'))\n"
              "socket.socket(fileno=fd).sendall(struct.pack('>I', 2**31) + b'{}')\n"
              "time.sleep(5)\n")
    try:
        with pytest.raises(CodeProcessFailure) as failed:
            process.run(forged, names=[])
    finally:
        process.close()
    assert failed.value.status == "code_error"
    assert "above the 4,194,304-byte limit" in failed.value.reason
